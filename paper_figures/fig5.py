"""Reproduce the paper's fig5 (thin script; the work is in studies.figures.fig5)."""

from studies.figures import run_cli

if __name__ == "__main__":
    raise SystemExit(run_cli("fig5"))
