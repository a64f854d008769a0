"""The documentation site builds with warnings as errors, and its API pages hold the public names.

``mkdocs build --strict`` fails on a broken link between pages, a missing anchor, a page left out
of the navigation and a docstring that mkdocstrings cannot read (a documented parameter the
signature does not have, for example), so the docs cannot drift from the code unnoticed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_docs_build_strict(tmp_path):
    site = tmp_path / "site"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"),
         "--site-dir", str(site)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    api = "".join(page.read_text(encoding="utf-8") for page in sorted((site / "api").glob("*/index.html")))
    for name in ("cellgrip.Formation", "cellgrip.load_scenario", "cellgrip.episode.EpisodeConfig",
                 "cellgrip.sim.Simulator", "cellgrip.hardware.TweezersRig", "planners.plan",
                 "studies.harness.run_study"):
        assert f'id="{name}"' in api, name
    assert (site / "index.html").is_file()


def test_readme_links_exist():
    """Every relative link and image of the README names a file of the checkout."""
    import re

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) + re.findall(r'<img src="([^"]+)"', text)
    local = [t for t in targets if "://" not in t]
    assert local, "the README links no page of the docs"
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, missing


def test_physics_page_holds_the_parameter_table_of_the_code():
    from studies.physics_table import block, page_block

    text = (ROOT / "docs" / "physics.md").read_text(encoding="utf-8")
    assert page_block(text) == block(), "docs/physics.md is stale: run python -m studies.physics_table --write docs/physics.md"
    for name in ("temperature_k", "sample_efficiency", "camera_noise_um"):
        assert f"`{name}`" in block()
