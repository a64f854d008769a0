"""The package data files: the hologram table and the fitted MPC model load, round-trip exactly
through their writers, and the generators write files that load."""

import copy
import json
import math
from importlib import resources

import pytest

from cellgrip.control import mpc_model
from cellgrip.holography import TABLE, table_from_json, table_to_json

DATA = resources.files("cellgrip") / "data"


def _same(a, b, path=""):
    """Equal values of equal types, floats bit for bit."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, dict):
        assert list(a) == list(b), path
        assert [type(k) for k in a] == [type(k) for k in b], path
        for k in a:
            _same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert a.hex() == b.hex(), path
    else:
        assert a == b, path


def test_hologram_table_loads_and_round_trips():
    text = (DATA / "hologram_table.json").read_text(encoding="utf-8")
    assert table_to_json(TABLE) == text  # the writer gives back the shipped file byte for byte
    _same(table_from_json(text), TABLE)
    assert set(TABLE) == {"settings", "formations", "rings", "switch"}
    assert set(TABLE["formations"]) == {"G2", "G3", "G4", "G6"}
    assert sorted(TABLE["rings"]) == list(range(1, 13))  # integer keys again
    for by_speed in TABLE["switch"].values():
        assert set(by_speed) == {"7", "8.5", "10"}
        for prof in by_speed.values():
            assert len(prof["s"]) == len(prof["intensity"]) == len(prof["progress"]) == 11
    assert TABLE["formations"]["G4"]["weakest_efficiency"] == 0.9179390515878854


def test_mpc_model_loads_and_round_trips():
    text = (DATA / "mpc_model.json").read_text(encoding="utf-8")
    assert mpc_model.model_to_json(mpc_model.MODEL) == text
    _same(mpc_model.model_from_json(text), mpc_model.MODEL)
    assert mpc_model.MODEL["identification"] == {"seed": 0, "duration_s": 15.0}
    for kind, dirs in mpc_model.IDENT_DIRECTIONS_DEG.items():
        for level in mpc_model.POWER_LEVELS:
            assert tuple(mpc_model.FITTED_GAINS[kind][level]) == dirs  # float direction keys
            assert all(isinstance(g, tuple) and len(g) == 5 for g in mpc_model.FITTED_GAINS[kind][level].values())
            assert 0.0 < mpc_model.FITTED_LAG_PHI[kind][level] < 1.0
            power_w, speed_um_s = mpc_model.FITTED_HOLD_SPEEDS[kind][level]
            assert power_w > 0 and speed_um_s > 0
    assert mpc_model.FITTED_GAINS["G4"]["table2"][22.5] == (0.4247, 0.5861, 0.4163, 0.2192, 0.0001)
    signed = copy.deepcopy(mpc_model.MODEL)
    signed["fitted_gains"]["G4"]["table2"][0.0] = (0.3, 0.5, 0.5, 0.2, -0.0)
    back = mpc_model.model_from_json(mpc_model.model_to_json(signed))
    assert math.copysign(1.0, back["fitted_gains"]["G4"]["table2"][0.0][4]) == -1.0  # -0.0 stays -0.0
    assert mpc_model.hold_speed_line("G3") == pytest.approx((0.5 - (1.0 / 0.28) * 0.12, 1.0 / 0.28))


def test_identify_mpc_writes_a_model_file_that_loads(tmp_path):
    from studies import identify_mpc

    out = tmp_path / "mpc_model.json"
    out.write_text((DATA / "mpc_model.json").read_text(encoding="utf-8"), encoding="utf-8")
    assert identify_mpc.main(["--formations", "G2", "--duration", "2", "--model", str(out)]) == 0
    model = mpc_model.model_from_json(out.read_text(encoding="utf-8"))
    assert model["identification"] == {"seed": 0, "duration_s": 2.0}
    assert tuple(model["fitted_gains"]["G2"]["table2"]) == mpc_model.IDENT_DIRECTIONS_DEG["G2"]
    for kind in ("G3", "G4", "G6"):  # the formations not identified keep their entries
        _same(model["fitted_gains"][kind], mpc_model.FITTED_GAINS[kind])
        _same(model["fitted_hold_speeds"][kind], mpc_model.FITTED_HOLD_SPEEDS[kind])
    assert mpc_model.model_to_json(model) == out.read_text(encoding="utf-8")
    json.loads(out.read_text(encoding="utf-8"))
