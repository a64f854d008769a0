"""Reproduce the paper's fig2 (thin script; the work is in studies.figures.fig2)."""

from studies.figures import run_cli

if __name__ == "__main__":
    raise SystemExit(run_cli("fig2"))
