"""Reproduce the paper's table2 (thin script; the work is in studies.figures.table2)."""

from studies.figures import run_cli

if __name__ == "__main__":
    raise SystemExit(run_cli("table2"))
