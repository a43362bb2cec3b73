#!/usr/bin/env python3
"""Assemble README.md from docs/readme/_head.md and the per-topic sections in docs/readme/.

Each developer owns one section file; this keeps README edits from colliding.
Run: .venv/bin/python scripts/assemble_readme.py
"""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["_head.md", "core.md", "nodes.md", "estimator.md", "bags.md", "analysis.md",
         "published.md", "_tail.md"]


def main() -> None:
    parts = []
    d = ROOT / "docs" / "readme"
    for name in ORDER:
        p = d / name
        if p.is_file():
            parts.append(p.read_text().strip() + "\n")
    (ROOT / "README.md").write_text("\n".join(parts))
    print(f"README.md: {sum(len(p) for p in parts)} characters from {len(parts)} sections")


if __name__ == "__main__":
    main()
