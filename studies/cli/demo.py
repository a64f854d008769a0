"""``cellgrip demo``: the README's main job — reproduce Fig. 2 and Fig. 5 and print their tables."""

from __future__ import annotations

from pathlib import Path

from studies import figures


def add_parser(sub):
    p = sub.add_parser("demo", help="the main job: reproduce Fig. 2 and Fig. 5 and print the tables",
                       description="Reproduce Fig. 2 and Fig. 5 into OUT/ and print the Fig. 5 table beside the paper's.")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    return p


def run(args) -> int:
    out = Path(args.out)
    figures.run_figure("fig2", out / "fig2")
    print()
    figures.run_figure("fig5", out / "fig5")
    print(f"\nfigures and JSON written under {out}/")
    return 0
