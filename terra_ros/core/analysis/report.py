"""Report of an analysis: JSON (the issue's schema plus context), Markdown and PNG plots."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..samples import CHANNELS

UNITS = {"sinkage_m": (1e3, "mm"), "drawbar_pull_N": (1.0, "N"),
         "normal_force_N": (1.0, "N"), "torque_Nm": (1.0, "N m")}


def to_json(result: dict) -> dict:
    """The JSON document: {"effects", "rms_before", "rms_after", ...} without internals."""
    out = {k: v for k, v in result.items() if not k.startswith("_")}
    return json.loads(json.dumps(out, default=_plain))


def _plain(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _fmt(v, ch):
    f, u = UNITS[ch]
    return f"{v * f:.4g} {u}"


def _not_measured(ax, ch) -> None:
    """An empty panel for a channel the source does not measure (nothing to plot)."""
    ax.text(0.5, 0.5, f"{ch}: not measured", transform=ax.transAxes, ha="center",
            va="center", fontsize=9, color="0.3")
    ax.set_yticks([])
    ax.set_ylabel(ch.rsplit("_", 1)[0], fontsize=8)


def _save_compact(fig, path) -> None:
    """PNG with an adaptive 64-colour palette (line plots survive it; ~3x smaller)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=72, format="png")
    buf.seek(0)
    Image.open(buf).convert("RGB").quantize(colors=64).save(path, optimize=True)


def plot_residuals(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = result["_internal"]
    ev = it["ev"]
    t = ev.t_rel
    fig, axes = plt.subplots(4, 1, figsize=(8, 6.4), sharex=True)
    for ax, ch in zip(axes, CHANNELS):
        if ch not in ev.channels:
            _not_measured(ax, ch)
            continue
        f, u = UNITS[ch]
        m = ev.used
        rb = (ev.meas[ch] - it["pred_before"][ch]) * f
        ra = (ev.meas[ch] - it["pred_after"][ch]) * f
        ax.plot(t[m], rb[m], color="0.6", lw=0.7, label="declared model")
        if result["effects"]:
            ax.plot(t[m], ra[m], color="C3", lw=0.7, label="with the effects found")
        ax.axvline(ev.split_s, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{ch.rsplit('_', 1)[0]}\n[{u}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    axes[0].set_title("residuals (measured - model); dashed: start of the held-out part", fontsize=9)
    axes[-1].set_xlabel("time [s]", fontsize=8)
    fig.tight_layout()
    _save_compact(fig, path)
    plt.close(fig)


def plot_spectra(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = result["_internal"]
    db, da = it["diag_before"], it["diag_after"]
    fig, axes = plt.subplots(4, 1, figsize=(8, 6.4), sharex=True)
    om_hi = 0.0
    for ax, ch in zip(axes, CHANNELS):
        if ch not in db.spectra:
            _not_measured(ax, ch)
            continue
        om, psd, floor = db.spectra[ch]
        f, u = UNITS[ch]
        band = om > 0
        top = 2 * np.pi * 8.0
        sel = band & (om < top)
        om_hi = max(om_hi, top)
        ax.semilogy(om[sel], psd[sel] * f * f, color="0.6", lw=0.7, label="declared model")
        ax.semilogy(om[sel], floor[sel] * f * f, color="0.3", lw=0.6, ls=":", label="noise floor")
        if result["effects"]:
            om2, psd2, _ = da.spectra[ch]
            sel2 = (om2 > 0) & (om2 < top)
            ax.semilogy(om2[sel2], psd2[sel2] * f * f, color="C3", lw=0.7, label="with the effects found")
        for lab, w in db.run_frequencies:
            if w < top:
                ax.axvline(w, color="C0", lw=0.5, alpha=0.5)
        for p in db.peaks:
            if p.channel == ch:
                ax.plot([p.frequency_rad_s], [np.interp(p.frequency_rad_s, om, psd) * f * f], "v",
                        color="C1", ms=5)
        ax.set_ylabel(f"{ch.rsplit('_', 1)[0]}\n[{u}^2]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title("residual periodograms; blue lines: the run's own frequencies, "
                      "triangles: significant peaks", fontsize=9)
    axes[-1].set_xlabel("frequency [rad/s]", fontsize=8)
    axes[-1].set_xlim(0, om_hi)
    fig.tight_layout()
    _save_compact(fig, path)
    plt.close(fig)


def markdown(result: dict, figures: dict | None = None, command: str | None = None) -> str:
    j = to_json(result)
    L = [f"# Analysis of `{j['source']}`", ""]
    if command:
        L += ["```", command, "```", ""]
    dm = j["declared_model"]
    L += [f"Declared model: {'thesis dynamic model' if dm['dynamic'] else 'classic model (no oscillation term)'}, "
          f"{dm['wheel']} wheel. Train {j['split']['train_s'][0]:.1f}-{j['split']['train_s'][1]:.2f} s, "
          f"held-out {j['split']['held_out_s'][0]:.2f}-{j['split']['held_out_s'][1]:.2f} s "
          f"(~{j['split']['n_eff_held_out']:.0f} effective samples per channel, from the residuals' "
          "own spectra).", ""]
    fit = dm["fitted"]
    L += ["Fitted soil constants (declared model, train part, MAP with the declared soil_prior): "
          + ", ".join(f"{k} = {v:.4g}" for k, v in fit.items()), ""]
    post = dm.get("soil_posterior") or {}
    if post:
        ridge = ("**phi and K lie on a ridge** (correlation {:+.2f}; {}): they are not "
                 "separately determined here; the data determine {}.".format(
                     post["phi_K_correlation"], post["ridge_direction"], post["determined_combination"])
                 if post["phi_K_ridge"] else
                 "phi and K are separately determined (correlation {:+.2f}).".format(post["phi_K_correlation"]))
        L += [f"Posterior stds: k'phi {post['kphi_prime_rel_std']:.1%}, phi {post['phi_deg_std']:.2g} deg, "
              f"K {post['K_rel_std']:.1%} (posterior/prior: k'phi "
              f"{post['posterior_over_prior_std']['kphi_prime']:.2f}, phi "
              f"{post['posterior_over_prior_std']['phi_deg']:.2f}, K "
              f"{post['posterior_over_prior_std']['K_m']:.2f}). " + ridge, ""]
    chn = j.get("channels")
    if chn:
        L += ["Channels not measured (CONTRACT \"Channels not measured\"); the analysis ran on "
              + ", ".join(chn["measured"]) + ":", ""]
        L += [f"- {t}" for t in chn["not_checked"]]
        L += [f"- {name} not offered: it must show in {ch}" for name, ch in chn["not_offered"].items()]
        L.append("")
    L += [f"**Conclusion: {j['conclusion']}.**", ""]
    if j["effects"]:
        L += ["| effect | kind | frequency [rad/s] | parameters | held-out criterion change | evidence |",
              "|---|---|---|---|---|---|"]
        for e in j["effects"]:
            fr = "" if e["frequency_rad_s"] is None else f"{e['frequency_rad_s']:.4g}"
            if e.get("harmonics"):
                fr += " (+ harmonics " + ", ".join(f"{h['frequency_rad_s']:.4g}" for h in e["harmonics"]) + ")"
            par = ", ".join(f"{k} = {v:.4g}" if isinstance(v, (int, float)) else f"{k} = {v}"
                            for k, v in e["parameters"].items())
            L.append(f"| {e['name']} | {e['kind']} | {fr} | {par} | {e['delta_criterion']:.1f} | {e['evidence']} |")
        L.append("")
    mf = j.get("model_form_residuals") or []
    if mf:
        L += ["Model-form residuals of the declared oscillation term (its shape is not the "
              "data's; not counted as undeclared effects):", "",
              "| channel | line [rad/s] | harmonic | amplitude |", "|---|---|---|---|"]
        for p in mf:
            lab = p["matches"][0]["law"] if p["matches"] else ""
            L.append(f"| {p['channel']} | {p['frequency_rad_s']:.4g} +- {p['frequency_sigma_rad_s']:.2g} "
                     f"| {lab} | {_fmt(p['amplitude'], p['channel'])} |")
        L.append("")
    nu = j.get("model_form_nuisance")
    if nu:
        band = f"{nu['band_hz']:.3g} Hz" if nu.get("band_hz") else "the whole band"
        L += [f"The declared grouser term's shape error was fitted as a nuisance before any "
              f"undeclared effect was screened: the data's harmonics 1-{nu['harmonics']} of "
              f"{nu['base']} are the model's times a gain common to all channels, compared "
              f"within the data's own bandwidth ({band}, from their spectra). Data over model, "
              "per harmonic: " + ", ".join(f"x{g['harmonic']} {g['gain']:.3g} at "
                                            f"{g['phase_rad']:+.2f} rad" for g in nu["data_over_model"][:6])
              + ". RMS held-out figures below are after it.", ""]
    L += ["| channel | held-out RMS before | after | ratio |", "|---|---|---|---|"]
    for ch in CHANNELS:
        b, a = j["rms_before"][ch], j["rms_after"][ch]
        if b is None:
            L.append(f"| {ch} | not measured | | |")
            continue
        L.append(f"| {ch} | {_fmt(b, ch)} | {_fmt(a, ch)} | {a / b if b else float('nan'):.3f} |")
    L.append("")
    d = j["diagnosis_before"]
    L += ["## Diagnosis of the declared model's residuals", ""]
    if d["peaks"]:
        L += ["| channel | peak [rad/s] | x noise floor | amplitude | matches |", "|---|---|---|---|---|"]
        for p in d["peaks"]:
            m = "; ".join(f"{x['law']} ({x['frequency_rad_s']:.4g})" for x in p["matches"]) or "none"
            L.append(f"| {p['channel']} | {p['frequency_rad_s']:.4g} +- {p.get('frequency_sigma_rad_s', 0):.2g} "
                     f"| {p['ratio_to_floor']:.0f} | {_fmt(p['amplitude'], p['channel'])} | {m} |")
        L.append("")
    else:
        L += ["No spectral peak above the noise floor.", ""]
    L += ["| channel | trend t | step t (at s) | low-frequency excess |", "|---|---|---|---|"]
    for ch in CHANNELS:
        if ch not in d["trend_t"]:
            L.append(f"| {ch} | not measured | | |")
            continue
        L.append(f"| {ch} | {d['trend_t'][ch]:.1f} | {d['step_t'][ch]:.1f} ({d['step_time_s'][ch]:.2f}) | "
                 f"{d['lowfreq_excess'][ch]:.1f} |")
    L.append("")
    if d["friction"]:
        f = d["friction"]
        L += ["Friction signature: relative error of the model's oscillation amplitude "
              + ", ".join(f"{ch} {f[ch]['amplitude_ratio_error']:+.2f}" for ch in f)
              + "; correlation with the sign of the rig velocity "
              + ", ".join(f"{ch} {f[ch]['corr_with_velocity_sign']:+.2f}" for ch in f) + ".", ""]
    if j["screened"]:
        L += ["## Candidates screened (linearised fit on train, criterion change on held-out)", "",
              "| round | candidate | kind | dH |", "|---|---|---|---|"]
        for s in j["screened"]:
            L.append(f"| {s['round']} | {s['name']} | {s['kind']} | {s['delta_H_linearised']:+.1f} |")
        L += ["", f"An effect is kept when it lowers the held-out criterion by more than "
              f"{j['criterion']['threshold']:g} and the whole-simulation refit confirms it.", ""]
    if figures:
        L += ["## Figures", ""]
        for cap, name in figures.items():
            L += [f"![{cap}]({name})", ""]
    L += [f"{j['simulations']} simulations, {j['wall_s']:.1f} s.", ""]
    return "\n".join(L)


def write_report(result: dict, out_dir, command: str | None = None) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"residuals before and after": "residuals.png", "residual spectra before and after": "spectra.png"}
    plot_residuals(result, out / "residuals.png")
    plot_spectra(result, out / "spectra.png")
    (out / "report.json").write_text(json.dumps(to_json(result), indent=1) + "\n")
    (out / "report.md").write_text(markdown(result, figs, command))
    return out / "report.md"
