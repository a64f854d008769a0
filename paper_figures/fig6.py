"""Reproduce the paper's fig6 (thin script; the work is in studies.figures.fig6)."""

from studies.figures import run_cli

if __name__ == "__main__":
    raise SystemExit(run_cli("fig6"))
