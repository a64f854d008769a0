"""Reproduce the paper's fig7 (thin script; the work is in studies.figures.fig7)."""

from studies.figures import run_cli

if __name__ == "__main__":
    raise SystemExit(run_cli("fig7"))
