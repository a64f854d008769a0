"""``cellgrip demo``: the README's main job — reproduce Fig. 2 and Fig. 5 and print their tables,
run one closed-loop episode per formation, one on camera frames with its overlay movie, and one on
the slmsuite rig with simulated devices (holograms on slmsuite's ``SimulatedSLM``)."""

from __future__ import annotations

from pathlib import Path

from studies import figures


def add_parser(sub):
    p = sub.add_parser("demo", help="the main job: Fig. 2, Fig. 5, one closed-loop episode per formation, one on "
                                    "camera frames and one on the slmsuite rig",
                       description="Reproduce Fig. 2 and Fig. 5 into OUT/ and print the Fig. 5 table beside the paper's; "
                                   "run one closed-loop episode per formation on fig5 and one on rendered camera frames "
                                   "with its overlay movie.")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--no-episodes", action="store_true", help="skip the closed-loop episodes on fig5")
    p.add_argument("--no-vision", action="store_true", help="skip the episode on camera frames and its overlay movie")
    p.add_argument("--no-slmsuite", action="store_true", help="skip the episode on the slmsuite rig")
    p.add_argument("--seed", type=int, default=1, help="seed of the closed-loop episodes (default 1)")
    return p


def run(args) -> int:
    out = Path(args.out)
    figures.run_figure("fig2", out / "fig2")
    print()
    figures.run_figure("fig5", out / "fig5")
    if not args.no_episodes:
        _episodes(out / "episodes", args.seed)
    if not args.no_vision:
        _vision_episode(out / "vision", args.seed)
    if not args.no_slmsuite:
        _slmsuite_episode(out / "slmsuite", args.seed)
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


def _vision_episode(out: Path, seed: int) -> None:
    """One episode on camera frames (G4 on the open scenario, opencv detector) and its overlay
    movie: what the loop sees."""
    from cellgrip.episode import WorldConfig
    from cellgrip.files import write_json
    from studies.episodes import resolve, run_episode
    from studies.overlay import FrameCollector, write_overlay_movie

    scenario, formation = resolve("open", "G4")
    world = WorldConfig(detector="opencv")
    collector = FrameCollector(every=3)
    print(f"\nClosed loop on camera frames (open, G4, opencv detector, seed {seed}):")
    result = run_episode(scenario, formation, seed=seed, world=world, on_vision_frame=collector)
    print("  " + result.record.summary())
    write_json(out / "record.json", result.record.to_dict())
    movie = write_overlay_movie(out / "overlay.mp4", collector, result, world.frames.grid,
                                footprint_radius_um=formation.footprint_radius)
    print(f"  overlay movie (frames, detections, estimates, traps, plan): {movie}")


def _slmsuite_episode(out: Path, seed: int) -> None:
    """One episode on the slmsuite rig with simulated devices (G4 on slm-strip): each command a
    hologram computed by the engine and displayed on slmsuite's SimulatedSLM, whose spots are the
    simulator's traps; frames of the sample camera detected by opencv."""
    from cellgrip.files import write_json
    from studies.episodes import run_episode

    print(f"\nClosed loop on the slmsuite rig (slm-strip, G4, SimulatedSLM 512 x 512, seed {seed}):")
    result = run_episode("slm-strip", "G4", seed=seed, rig="slmsuite-sim")
    print("  " + result.record.summary())
    write_json(out / "record.json", result.record.to_dict())
