"""The legal and citation files: CITATION.cff parses and names this version, LICENSE is BSD-3-Clause."""

import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def test_citation_file_parses_and_matches_the_project():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert cff["cff-version"] == "1.2.0"
    assert cff["title"] == project["name"] == "cellgrip"
    assert cff["version"] == project["version"]
    assert cff["license"] == project["license"] == "BSD-3-Clause"
    assert cff["authors"] == [{"name": "The cellgrip developers"}]
    (paper,) = cff["references"]
    assert paper["title"] == "Automated Indirect Transport of Biological Cells Using Planar Gripper Formations"
    assert [a["family-names"] for a in paper["authors"]] == ["Chowdhury", "Thakur", "Wang", "Svec", "Losert", "Gupta"]
    assert paper["year"] == 2012


def test_license_is_bsd_3_clause():
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("BSD 3-Clause License")
    assert "Copyright (c) 2026, the cellgrip developers" in text
    assert "Neither the name of the copyright holder" in text
