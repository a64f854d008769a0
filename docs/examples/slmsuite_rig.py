"""Run cellgrip's closed loop on a holographic tweezers driven through slmsuite.

As shipped, the devices are simulated: slmsuite's ``SimulatedSLM`` displays the holograms, and a
sample camera renders the simulated sample (the traps are where the displayed hologram puts
them). On a rig, build the SLM, the sample camera and the laser from your own classes in
``lab_rig()`` and pass them to ``SlmsuiteRig``: nothing else changes.

    python docs/examples/slmsuite_rig.py [--formation G4] [--realtime] [--timeout S]
"""

from __future__ import annotations

import argparse

import planners
from cellgrip.episode import EpisodeConfig, run_episode
from cellgrip.formations import Formation
from cellgrip.hardware import SlmsuiteRig
from cellgrip.hardware.slmsuite_sim import simulated_slmsuite_rig
from cellgrip.scenario import load_scenario


def lab_rig(pixel_um: float, origin_um=(0.0, 0.0)) -> SlmsuiteRig:
    """A rig on real devices (not called here): your SLM, camera and laser classes."""
    from slmsuite.hardware.cameras.basler import Basler  # your sample camera (any slmsuite Camera)
    from slmsuite.hardware.slms.meadowlark import Meadowlark  # your SLM (any slmsuite SLM)

    from cellgrip.vision import PixelGrid, make_detector

    slm = Meadowlark()
    camera = Basler()
    grid = PixelGrid(pixel_um, camera.shape[1], camera.shape[0], origin_um)
    detector = make_detector("opencv", grid)

    class Laser:  # your laser's driver: set_power_w(total_w)
        def set_power_w(self, total_w: float) -> None:
            ...

    # fourier=...: the sample-µm -> SLM-frequency map your calibration measured (cellgrip.holography.FourierMap)
    return SlmsuiteRig(slm, camera, detector, laser=Laser())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formation", default="G4")
    ap.add_argument("--realtime", action="store_true", help="tie the simulated sample to the wall clock")
    ap.add_argument("--timeout", type=float, default=None, help="episode time budget, s")
    args = ap.parse_args(argv)
    scenario = load_scenario("slm-strip")
    formation = Formation(args.formation)
    rig, on_frame = simulated_slmsuite_rig(scenario, formation, seed=0, realtime=args.realtime)
    try:
        result = run_episode(rig, scenario, formation, planners.get_planner("astar"),
                             EpisodeConfig(timeout_s=args.timeout), seed=0, on_frame=on_frame)
    finally:
        rig.close()
    print(result.record.summary())
    holo = sorted(rig.stage_ms["hologram"])
    print(f"  {rig.ticks} ticks written, {rig.missed_ticks} missed; hologram median "
          f"{holo[len(holo) // 2]:.1f} ms; outcome {result.record.outcome}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
