"""A reader of ROS 2 YAML launch files (the subset this package's launch files use).

``ros2 launch`` is not on the package index this project installs from, so ``terra-ros
launch FILE`` reads the same file and starts exactly what it declares: each ``node`` with
its executable as installed (``<venv>/bin/<exec>`` or ``<prefix>/lib/<pkg>/<exec>`` on
AMENT_PREFIX_PATH), its ``name``, ``namespace`` (plus any ``push_ros_namespace`` of the
groups around it), its ``param`` entries (``name``/``value`` and ``from`` a params file, in
order) and its ``remap`` entries, as ``--ros-args`` of one process per node.

Supported (the launch_yaml format of ROS 2 Jazzy):

* ``launch:`` a list of entities: ``arg`` (``name``, ``default``, ``description``),
  ``node`` (``pkg``, ``exec``, ``name``, ``namespace``, ``param``, ``remap``, ``output``,
  ``args``), ``group`` (a list, or ``children:`` with ``scoped``/``forwarding``) and
  ``push_ros_namespace`` / ``push-ros-namespace`` (``namespace``);
* substitutions ``$(var NAME)``, ``$(find-pkg-share PKG)``, ``$(env NAME [DEFAULT])``,
  ``$(dirname)``.

Anything else (``include``, ``let``, ``executable``, ``if``/``unless``, other
substitutions, a missing argument) is a one-line :class:`LaunchError` naming it -- never
something silently skipped.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .childproc import die_with_parent

REPO_LAUNCH_DIR = Path(__file__).resolve().parents[2] / "launch"
_SUBST = re.compile(r"\$\(([^()]*)\)")
_NODE_KEYS = {"pkg", "exec", "name", "namespace", "param", "remap", "output", "args"}
_ARG_KEYS = {"name", "default", "description"}


class LaunchError(ValueError):
    """A launch file this reader cannot run exactly (one line: the file, where, why)."""


@dataclass
class NodeSpec:
    """One declared node: what ``ros2 launch`` would start."""
    pkg: str
    executable: str
    name: str | None = None
    namespace: str = "/"
    params: list = field(default_factory=list)      # ("file", path) or ("value", name, value)
    remaps: list = field(default_factory=list)      # (from, to)
    args: list = field(default_factory=list)

    @property
    def full_name(self) -> str:
        base = self.name or self.executable
        return (self.namespace.rstrip("/") + "/" + base) if self.namespace != "/" else "/" + base

    def ros_args(self) -> list[str]:
        out = ["--ros-args"]
        if self.name:
            out += ["-r", f"__node:={self.name}"]
        if self.namespace != "/":
            out += ["-r", f"__ns:={self.namespace}"]
        for a, b in self.remaps:
            out += ["-r", f"{a}:={b}"]
        for p in self.params:
            if p[0] == "file":
                out += ["--params-file", str(p[1])]
            else:
                out += ["-p", f"{p[1]}:={_param_text(p[2])}"]
        return out

    def command(self) -> list[str]:
        return [find_executable(self.pkg, self.executable), *self.args, *self.ros_args()]


def _param_text(value) -> str:
    """A parameter value as ``-p name:=VALUE`` text (YAML, which rcl parses back)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_param_text(v) for v in value) + "]"
    text = str(value)
    try:
        plain = bool(text) and isinstance(yaml.safe_load(text), str)
    except yaml.YAMLError:
        plain = False
    # a string that YAML would read as another type (or not at all) is quoted
    return text if plain else "'" + text.replace("'", "''") + "'"


def package_share(pkg: str) -> Path:
    """share/<pkg> of an installed package (ament index), or this checkout for terra_ros."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(pkg))
    except Exception:
        pass
    venv_share = Path(sys.prefix) / "share" / pkg
    if venv_share.is_dir():
        return venv_share
    if pkg == "terra_ros":
        return REPO_LAUNCH_DIR.parent
    raise LaunchError(f"package {pkg} not found (no share/{pkg} on AMENT_PREFIX_PATH)")


def find_executable(pkg: str, name: str) -> str:
    """The installed executable ``name`` of ``pkg`` (what ``ros2 run pkg name`` runs)."""
    for prefix in [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]:
        cand = Path(prefix) / "lib" / pkg / name
        if cand.is_file() and os.access(cand, os.X_OK):
            return str(cand)
    if pkg == "terra_ros":
        cand = Path(sys.executable).with_name(name)        # the venv's console script
        if cand.is_file():
            return str(cand)
        found = shutil.which(name)
        if found:
            return found
    raise LaunchError(f"executable {name} of package {pkg} not found (looked in "
                      f"<AMENT_PREFIX_PATH>/lib/{pkg} and beside {sys.executable})")


def resolve_launch_file(name: str) -> Path:
    """A path as given, else a name in share/terra_ros/launch or this checkout's launch/."""
    p = Path(name).expanduser()
    if p.is_file():
        return p
    for d in (Path(sys.prefix) / "share" / "terra_ros" / "launch", REPO_LAUNCH_DIR):
        for cand in (d / name, d / f"{name}.launch.yaml"):
            if cand.is_file():
                return cand
    raise LaunchError(f"launch file not found: {name} (searched the working directory, "
                      f"share/terra_ros/launch, {REPO_LAUNCH_DIR})")


class _Reader:
    def __init__(self, path: Path, args: dict):
        self.path = path
        self.given = dict(args)
        self.vars: dict[str, str] = {}
        self.used_given: set[str] = set()
        self.declared: dict[str, dict] = {}

    def fail(self, where: str, why: str):
        raise LaunchError(f"{self.path}: {where}: {why}")

    # -- substitutions
    def subst(self, value, where: str):
        if isinstance(value, list):
            return [self.subst(v, where) for v in value]
        if not isinstance(value, str):
            return value
        had = bool(_SUBST.search(value))

        def one(m):
            parts = m.group(1).split()
            if not parts:
                self.fail(where, "empty substitution $()")
            kind, rest = parts[0], parts[1:]
            if kind == "var" and len(rest) == 1:
                if rest[0] not in self.vars:
                    self.fail(where, f"$(var {rest[0]}): no argument {rest[0]} declared before it")
                return self.vars[rest[0]]
            if kind == "find-pkg-share" and len(rest) == 1:
                return str(package_share(rest[0]))
            if kind == "env" and len(rest) in (1, 2):
                v = os.environ.get(rest[0], rest[1] if len(rest) == 2 else None)
                if v is None:
                    self.fail(where, f"$(env {rest[0]}): not set and no default")
                return v
            if kind == "dirname" and not rest:
                return str(self.path.resolve().parent)
            self.fail(where, f"unsupported substitution $({m.group(1)}) "
                             f"(supported: var, find-pkg-share, env, dirname)")
        out = _SUBST.sub(one, value)
        if had:
            try:                      # what launch does with a substituted value: YAML typing
                typed = yaml.safe_load(out)
            except yaml.YAMLError:
                return out
            return typed if isinstance(typed, (bool, int, float, str)) else out
        return out

    # -- entities
    def entities(self, items, namespace: str, where: str) -> list[NodeSpec]:
        if not isinstance(items, list):
            self.fail(where, "expected a list of entities")
        nodes: list[NodeSpec] = []
        ns = namespace
        for k, item in enumerate(items):
            here = f"{where}[{k}]"
            if not isinstance(item, dict) or len(item) != 1:
                self.fail(here, "each entity is a one-key mapping (arg:, node:, group: ...)")
            (kind, body), = item.items()
            if kind == "arg":
                self.arg(body, here)
            elif kind == "node":
                nodes.append(self.node(body, ns, here))
            elif kind == "group":
                nodes += self.group(body, ns, here)
            elif kind in ("push_ros_namespace", "push-ros-namespace"):
                if not isinstance(body, dict) or set(body) != {"namespace"}:
                    self.fail(here, f"{kind} takes exactly 'namespace'")
                ns = _join_ns(ns, str(self.subst(body["namespace"], here)))
            else:
                self.fail(here, f"unsupported launch entity '{kind}' (supported: arg, node, "
                                f"group, push_ros_namespace)")
        return nodes

    def arg(self, body, where: str) -> None:
        if not isinstance(body, dict) or "name" not in body:
            self.fail(where, "arg needs a name")
        extra = set(body) - _ARG_KEYS
        if extra:
            self.fail(where, f"arg: unsupported key(s) {', '.join(sorted(extra))}")
        name = str(body["name"])
        self.declared[name] = body
        if name in self.given:
            self.vars[name] = str(self.given[name])
            self.used_given.add(name)
        elif "default" in body:
            self.vars[name] = str(self.subst(body["default"], where))
        else:
            self.fail(where, f"argument {name} has no default: give {name}:=VALUE")

    def group(self, body, namespace: str, where: str) -> list[NodeSpec]:
        if isinstance(body, dict):
            extra = set(body) - {"children", "scoped", "forwarding"}
            if extra:
                self.fail(where, f"group: unsupported key(s) {', '.join(sorted(extra))}")
            if body.get("scoped", True) is not True or body.get("forwarding", True) is not True:
                self.fail(where, "group: only scoped, forwarding groups are supported")
            body = body.get("children", [])
        saved = dict(self.vars)
        try:
            return self.entities(body, namespace, where + ".group")
        finally:
            self.vars = saved            # a scoped group's arguments stay inside it

    def node(self, body, namespace: str, where: str) -> NodeSpec:
        if not isinstance(body, dict):
            self.fail(where, "node must be a mapping")
        extra = set(body) - _NODE_KEYS
        if extra:
            self.fail(where, f"node: unsupported key(s) {', '.join(sorted(extra))}")
        for key in ("pkg", "exec"):
            if key not in body:
                self.fail(where, f"node needs '{key}'")
        spec = NodeSpec(pkg=str(self.subst(body["pkg"], where)),
                        executable=str(self.subst(body["exec"], where)))
        if "name" in body:
            spec.name = str(self.subst(body["name"], where))
        ns = str(self.subst(body.get("namespace", ""), where))
        spec.namespace = ns if ns.startswith("/") else _join_ns(namespace, ns)
        spec.namespace = "/" + spec.namespace.strip("/")
        for k, prm in enumerate(body.get("param") or []):
            here = f"{where}.param[{k}]"
            if isinstance(prm, dict) and set(prm) == {"from"}:
                path = Path(str(self.subst(prm["from"], here)))
                if not path.is_file():
                    self.fail(here, f"params file not found: {path}")
                spec.params.append(("file", path))
            elif isinstance(prm, dict) and set(prm) == {"name", "value"}:
                spec.params.append(("value", str(prm["name"]), self.subst(prm["value"], here)))
            else:
                self.fail(here, "a param is {name: ..., value: ...} or {from: FILE}")
        for k, rmp in enumerate(body.get("remap") or []):
            here = f"{where}.remap[{k}]"
            if not (isinstance(rmp, dict) and set(rmp) == {"from", "to"}):
                self.fail(here, "a remap is {from: ..., to: ...}")
            spec.remaps.append((str(self.subst(rmp["from"], here)), str(self.subst(rmp["to"], here))))
        if "args" in body:
            spec.args = shlex.split(str(self.subst(body["args"], where)))
        if body.get("output", "screen") not in ("screen", "log", "both"):
            self.fail(where, f"node: output must be screen, log or both (got {body['output']!r})")
        return spec


def _join_ns(base: str, ns: str) -> str:
    if ns.startswith("/"):
        return "/" + ns.strip("/")
    parts = [p for p in (base.strip("/"), ns.strip("/")) if p]
    return "/" + "/".join(parts)


def load(path, args: dict | None = None) -> list[NodeSpec]:
    """The nodes a launch file declares, with ``args`` (name -> value) for its ``arg`` s."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise LaunchError(f"{path}: cannot read: {exc}") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "malformed YAML"
        raise LaunchError(f"{path}: malformed YAML: {first}") from None
    if not isinstance(doc, dict) or set(doc) != {"launch"}:
        raise LaunchError(f"{path}: a YAML launch file is one mapping 'launch: [...]'")
    reader = _Reader(path, args or {})
    nodes = reader.entities(doc["launch"], "/", "launch")
    unknown = set(reader.given) - reader.used_given
    if unknown:
        known = ", ".join(sorted(reader.declared)) or "none"
        raise LaunchError(f"{path}: unknown argument(s) {', '.join(sorted(unknown))} "
                          f"(declared: {known})")
    names = [n.full_name for n in nodes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LaunchError(f"{path}: two nodes would have the same name {', '.join(dup)}")
    return nodes


def parse_assignments(items) -> dict:
    """``name:=value`` command-line arguments (what ``ros2 launch`` takes)."""
    out = {}
    for item in items:
        if ":=" not in item:
            raise LaunchError(f"launch argument must be NAME:=VALUE (got {item!r})")
        k, v = item.split(":=", 1)
        if not k:
            raise LaunchError(f"launch argument must be NAME:=VALUE (got {item!r})")
        out[k] = v
    return out


def start(nodes: list[NodeSpec], env: dict | None = None, log_dir=None) -> list[subprocess.Popen]:
    """One process per node (own process group each); logs to ``log_dir/<full name>.log``."""
    procs = []
    try:
        for n in nodes:
            out = None
            if log_dir is not None:
                out = open(Path(log_dir) / (n.full_name.strip("/").replace("/", "_") + ".log"), "w")
            procs.append(subprocess.Popen(n.command(), env=env, stdout=out,
                                          stderr=subprocess.STDOUT if out else None,
                                          start_new_session=True,
                                          preexec_fn=die_with_parent))
            if out is not None:
                out.close()
    except BaseException:
        stop(procs)
        raise
    return procs


def stop(procs, timeout: float = 5.0) -> None:
    """SIGINT every process (a clean rclpy shutdown), then SIGKILL what is still running."""
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    end = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(end - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout)
