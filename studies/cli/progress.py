"""The progress bar of a closed-loop episode on stderr (``cellgrip run``)."""

from __future__ import annotations

import sys


class EpisodeProgress:
    """The progress bar of an episode on stderr: simulated seconds against the time budget.

    Silent with ``quiet`` or when stderr is not a terminal (no carriage returns in log files).
    """

    def __init__(self, desc: str, quiet: bool):
        from tqdm import tqdm

        enabled = not quiet and sys.stderr.isatty()
        self.bar = tqdm(total=1.0, unit="s", desc=desc, leave=False, file=sys.stderr,
                        bar_format="{desc}: {n:.0f}/{total:.0f} s simulated |{bar}| {elapsed}") if enabled else None
        self.calls = 0

    def __call__(self, t: float, budget: float) -> None:
        self.calls += 1
        if self.bar is not None and self.calls % 15 == 0:  # about once per simulated second
            self.bar.total = round(budget, 1)
            self.bar.n = min(round(t, 1), self.bar.total)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
