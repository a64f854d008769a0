"""``cellgrip demo``: the README's main job — reproduce Fig. 2 and Fig. 5 and print their tables."""

from __future__ import annotations

from pathlib import Path

from studies import figures


def add_parser(sub):
    p = sub.add_parser("demo", help="the main job: Fig. 2, Fig. 5 and one closed-loop episode per formation",
                       description="Reproduce Fig. 2 and Fig. 5 into OUT/ and print the Fig. 5 table beside the paper's.")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--no-episodes", action="store_true", help="skip the closed-loop episodes on fig5")
    p.add_argument("--seed", type=int, default=1, help="seed of the closed-loop episodes (default 1)")
    return p


def run(args) -> int:
    out = Path(args.out)
    figures.run_figure("fig2", out / "fig2")
    print()
    figures.run_figure("fig5", out / "fig5")
    if not args.no_episodes:
        _episodes(out / "episodes", args.seed)
    print(f"\nfigures and JSON written under {out}/")
    return 0


def _episodes(out: Path, seed: int) -> None:
    """One closed-loop episode per formation on fig5.toml; print and save their records."""
    from cellgrip.files import write_json
    from cellgrip.formations import KINDS
    from studies.episodes import run_episode

    print(f"\nClosed loop on fig5 (simulated rig, obstacles diffusing, seed {seed}):")
    records = {}
    for kind in KINDS:
        rec = run_episode("fig5", kind, seed=seed).record
        records[kind] = rec.to_dict()
        print("  " + rec.summary())
    write_json(out / "episodes.json", records)
