"""design.json's typed record, constraint identities, and the options named by field.

The design.json files under tests/data were written by dualdob before the record existed
(``dualdob tune --model platform --starts 2``, and a jitter-objective tune with
``--disturbance-psd``): the record must read them and write them back unchanged.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest

from dualdob.constraints import CONSTRAINTS, by_label, labelled
from dualdob.designdoc import DesignRecord, DiskMargins
from dualdob.errors import DesignFileError, OptionError
from dualdob.tuning import RunOptions, TuneSpec

DATA = Path(__file__).resolve().parent / "data"
OLDER = sorted(DATA.glob("design_v1_*.json"))


def test_older_files_are_there():
    assert len(OLDER) >= 2, OLDER


@pytest.mark.parametrize("path", OLDER, ids=lambda p: p.stem)
def test_record_round_trip_of_an_older_file_is_exact(path):
    """from_json then to_json gives the same object, keys in the same order (the JSON text of
    both, written the same way, is equal character for character)."""
    doc = json.loads(path.read_text())
    rec = DesignRecord.from_json(doc, str(path))
    assert json.dumps(rec.to_json()) == json.dumps(doc)
    # ... and a second pass through the record is a fixed point
    assert json.dumps(DesignRecord.from_json(rec.to_json()).to_json()) == json.dumps(doc)


@pytest.mark.parametrize("path", OLDER, ids=lambda p: p.stem)
def test_record_fields_agree_with_the_dict(path):
    """The typed record holds what the dict holds (a second way to read the same file)."""
    doc = json.loads(path.read_text())
    rec = DesignRecord.from_json(doc)
    # constraints: keyed by id in the record, by label in the file, every label a registered one
    assert [CONSTRAINTS[k].label for k in rec.constraints] == list(doc["constraints"])
    for k, v in rec.constraints.items():
        assert v.to_json() == doc["constraints"][CONSTRAINTS[k].label]
    assert [CONSTRAINTS[k].label for k in rec.dense_check.exceeded] == doc["dense_check"]["exceeded"]
    assert rec.objective.band_average_db == doc["objective"]["band_average_db"]
    assert rec.predicted_noise.tuned.rms_urad == doc["predicted_noise"]["tuned"]["rms_urad"]
    for p in ("u", "r_a", "v"):
        assert rec.disk_margins.design.point(p).alpha == doc["disk_margins"]["design"][p]["alpha"]
    assert [a.constraint for a in rec.active_constraints] == [a["constraint"] for a in doc["active_constraints"]]
    assert rec.inputs.band_hz == tuple(doc["inputs"]["options"]["band_hz"])
    assert rec.Cfa.num == doc["Cfa"]["num"] and set(rec.Cfa.parameters()) <= set(doc["Cfa"])
    if "jitter" in doc:
        assert {k: b.total_urad for k, b in rec.jitter.budgets.items()} == \
            {k: b["total_urad"] for k, b in doc["jitter"]["budgets"].items()}


def test_a_file_without_the_goal_sections_reads_and_writes_back_without_them():
    doc = json.loads(OLDER[0].read_text())
    for k in ("disk_margins", "fallback", "firmware", "notch_box_hz", "jitter", "predicted_noise"):
        doc.pop(k, None)
    rec = DesignRecord.from_json(doc)
    assert rec.disk_margins is None and rec.fallback is None and rec.predicted_noise is None
    assert rec.to_json() == doc and list(rec.to_json()) == list(doc)


def test_a_section_of_the_wrong_kind_is_a_design_file_error_naming_it():
    with pytest.raises(DesignFileError, match=r"design.json.disk_margins.goal: expected an object, got list"):
        DesignRecord.from_json({"disk_margins": {"goal": [1, 2]}})
    with pytest.raises(DesignFileError, match=r"x.json.constraints: expected an object"):
        DesignRecord.from_json({"constraints": [1]}, "x.json")
    # a label no version wrote (a file edited by hand) is kept under its own label
    rec = DesignRecord.from_json({"constraints": {"my goal": {"value": 1.0}}})
    assert list(rec.constraints) == ["my goal"] and rec.to_json() == {"constraints": {"my goal": {"value": 1.0}}}


def test_disk_margin_sets_name_their_points():
    dm = DiskMargins.from_json({"design": {"structure": "dual_dob", "u": {"alpha": 0.7}}})
    assert dm.design.points() == ["u"] and dm.design.point("u").alpha == 0.7
    assert dm.design.point("v").keys == ()          # an empty point where the file has none


def test_constraints_have_unique_ids_and_labels():
    ids = list(CONSTRAINTS)
    labels = [c.label for c in CONSTRAINTS.values()]
    assert len(set(labels)) == len(labels)
    assert all(i.isidentifier() for i in ids)
    assert all(by_label(c.label) is c for c in CONSTRAINTS.values())
    assert labelled({"peak": 1}) == {"peak |E_dual| [dB]": 1}
    spec_fields = {f.name for f in fields(TuneSpec)}
    assert all(set(c.option) <= spec_fields for c in CONSTRAINTS.values()), "options are TuneSpec fields"


def test_every_option_field_has_a_flag_and_errors_name_it(cli):
    """The CLI maps every TuneSpec and RunOptions field to one of its flags (read from its own
    options), and a refused option is named by that flag; the Python API names the field."""
    from dualdob.cli.cmd_tune import flag_of

    names = {f.name for f in fields(TuneSpec)} | ({f.name for f in fields(RunOptions)} - {"stages"})
    flags = {n: flag_of(n) for n in names}
    assert all(v and v.startswith("--") for v in flags.values()), flags
    assert flags["robust_latency_frames"] == "--robust-latency" and flags["band_hz"] == "--band"
    with pytest.raises(OptionError) as exc:
        from dualdob.platform import load_platform

        TuneSpec(robust_latency_frames=9).validate(load_platform())
    assert exc.value.field == "robust_latency_frames" and str(exc.value).startswith("robust_latency_frames: 9 frames")
    r = cli("tune", "--model", "platform", "--robust-latency", "9")
    assert r.returncode == 2 and r.stderr == "dualdob: error: --robust-latency: 9 frames must lie in 0..5\n"
    r = cli("tune", "--model", "platform", "--family", "paper", "--order", "3")
    assert r.returncode == 2 and r.stderr == ("dualdob: error: --order: the paper family has a fixed order; use --family "
                                        "fixed-order --order N\n")
    r = cli("tune", "--model", "platform", "--starts", "0")
    assert r.returncode == 2 and r.stderr == "dualdob: error: --starts: 0 must be at least 1\n"
