"""The fleet's unit record (``unit.json``): typed parts, exact round trip, older files, the options' hash.

The round trip of the files a real run writes is checked in tests/test_fleet.py (every unit.json of
its lots); here: a record built in code leaves out the parts a unit did not reach, an older file
that lacks keys loads with the defaults and is written back without them, keys a newer writer
added are kept, a file that is not a unit record is refused (or, through the runner, read as
missing), and the options hash as the literal dict the command line wrote before the record.
"""

from __future__ import annotations

import copy
import json

import pytest

from dualdob.errors import DesignFileError
from dualdob.fleet.inputs import unit_hash
from dualdob.fleet.outliers import OutlierReport
from dualdob.fleet.record import UnitOptions, UnitRecord
from dualdob.fleet.runner import read_unit_record
from dualdob.fleet.summary import csv_rows
from dualdob.tuning import RunOptions

#: The options object a `fleet run --starts 1 --verify` wrote (its key order is the file's).
OPTIONS = {"band_hz": [1.0, 20.0], "starts": 1, "budget_s": 60.0, "verify": True, "verify_freqs_hz": [1.0, 2.0],
           "verify_duration_s": 2.0, "formats": ["f32", "q31"], "gp_form": "auto", "identify_only": False, "seed": 0}


def _passed() -> dict:
    """A passed unit's record in the layout `fleet run` writes (values shortened)."""
    p = {"value": 2e-3, "unit": "rad/s^2/V", "ci95": [1.99e-3, 2.01e-3]}
    return {
        "schema": "dualdob.fleet-unit", "version": 1, "unit": "unit-0000", "source": "sw/unit-0000.h5",
        "input_hash": "ab", "options": dict(OPTIONS), "timings_s": {"identify": 3.2, "total": 11.8},
        "identified": {"Ga": {"Ka": p, "wn": {**p, "value": 41.0, "unit": "rad/s", "ci95": [40.9, 41.1]}},
                       "covariance": {"params": ["Ka", "wn"], "matrix": [[1e-12, 0.0], [0.0, 1e-3]]},
                       "Gp": None, "warnings": [],
                       "truth_check": {"Ka": {"truth": 2e-3, "estimate": 2e-3, "rel_error": 0.0, "covered": True}}},
        "tuned": {"band_average_db": -20.5, "worst_inband_db": -8.0,
                  "predicted_rejection": {"freq_hz": [1.0, 2.0], "E0_db": [-30.0, -20.0], "Eacc_db": [-40.0, -30.0],
                                          "Edual_db": [-50.0, -35.0], "improvement_dual_db": [-20.0, -15.0]},
                  "noise_rms_urad": 3.0, "noise_three_loops_urad": 2.5, "noise_increase_db": 1.6,
                  "active_constraints": ["peak |E_dual| [dB]"], "disk_margins": {},
                  "design": {"Cfa": {"num": [1.0], "den": [1.0, 2.0]}, "Cfp": {"num": [3.0], "den": [1.0, 4.0]}}},
        "analysis": {"stable": True, "spectral_radius": 0.97,
                     "margins": {"position": {"gain_margin_db": 9.0, "phase_crossover_hz": 50.0,
                                              "phase_margin_deg": 40.0, "gain_crossover_hz": 12.0}},
                     "curve": {"freq_hz": [0.1, 1.0], "improvement_dual_db": [-30.0, -20.0], "E0_db": [-50.0, -30.0]}},
        "verify": {"freq_hz": [1.0, 2.0], "rms_urad": {"dual_dob": [0.5, 0.7]}},
        "status": "passed", "reason": "", "stage": "done", "worker": {"pid": 7, "peak_rss_mb": 460.0},
        "outputs": {"model.json": "00"},
    }


def _text(obj: dict) -> str:
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def test_a_passed_record_round_trips_and_reads_as_attributes():
    doc = _passed()
    rec = UnitRecord.from_json(copy.deepcopy(doc))
    assert _text(rec.to_json()) == _text(doc)
    assert rec.passed and rec.options.run == RunOptions(starts=1, budget_s=60.0)
    assert rec.identified.Ga["wn"].ci95 == [40.9, 41.1] and rec.identified.truth_check["Ka"].covered is True
    assert rec.tuned.design["Cfp"].den == [1.0, 4.0] and rec.analysis.margins["position"].phase_margin_deg == 40.0
    assert rec.analysis.curve.freq_hz == [0.1, 1.0] and rec.verify.rms_urad["dual_dob"] == [0.5, 0.7]


def test_an_older_record_without_newer_keys_loads_and_is_written_back_without_them():
    doc = _passed()
    for part, key in ((doc, "worker"), (doc, "verify"), (doc["options"], "gp_form"), (doc["options"], "seed"),
                      (doc["tuned"], "disk_margins"), (doc["tuned"], "noise_three_loops_urad"),
                      (doc["analysis"], "curve"), (doc["identified"], "truth_check")):
        del part[key]
    rec = UnitRecord.from_json(copy.deepcopy(doc))
    assert _text(rec.to_json()) == _text(doc)
    assert rec.worker is None and rec.verify is None and rec.analysis.curve is None
    assert rec.options.gp_form == "auto" and rec.options.seed == 0 and rec.tuned.disk_margins is None
    header, rows = csv_rows({"unit-0000": rec}, _no_statistic(["unit-0000"]))
    assert rows[0]["Ka"] == 2e-3 and rows[0]["wn_hi"] == 41.1 and rows[0]["gm_position_db"] == 9.0
    assert rows[0]["improvement_2hz_db"] == -15.0 and not any(k.startswith("dual_dob_rms") for k in header)


def test_keys_a_newer_writer_added_are_kept():
    doc = _passed()
    doc["site"] = "line 2"
    doc["options"]["retries"] = 3
    doc["tuned"]["order"] = 3
    assert _text(UnitRecord.from_json(copy.deepcopy(doc)).to_json()) == _text(doc)


def test_a_record_built_in_code_has_only_the_parts_the_unit_reached():
    rec = UnitRecord(unit="u", options=UnitOptions.from_json(OPTIONS), status="failed", reason="read: bad", stage="read")
    doc = rec.to_json()
    assert list(doc) == ["schema", "version", "unit", "source", "input_hash", "options", "timings_s", "status",
                         "reason", "stage"]
    assert doc["options"] == OPTIONS and list(doc["options"]) == list(OPTIONS)
    assert _text(UnitRecord.from_json(doc).to_json()) == _text(doc)


def test_options_built_by_the_command_line_hash_as_the_dict_it_wrote():
    """Same hash as the literal options: a fleet folder written before the record resumes without redoing a unit."""
    built = UnitOptions(band_hz=(1.0, 20.0), run=RunOptions(starts=1, budget_s=60.0), verify=True,
                        verify_freqs_hz=(1.0, 2.0), verify_duration_s=2.0, formats=("f32", "q31"))
    assert built.to_json() == OPTIONS and list(built.to_json()) == list(OPTIONS)
    assert unit_hash(b"s", b"p", built.to_json()) == unit_hash(b"s", b"p", OPTIONS)


@pytest.mark.parametrize("bad", [[], {"identified": "x"}, {"options": [1]}, {"tuned": {"design": []}}])
def test_not_a_unit_record_is_refused_and_read_as_missing(tmp_path, bad):
    with pytest.raises(DesignFileError):
        UnitRecord.from_json(bad)
    (tmp_path / "unit.json").write_text(json.dumps(bad))
    assert read_unit_record(tmp_path) is None


def _no_statistic(names: list[str]) -> OutlierReport:
    import numpy as np

    return OutlierReport((), names, np.full(len(names), np.nan), float("nan"), [], np.zeros(0), np.zeros((0, 0)), 0, 0.01)


def test_record_examples():
    """The module's Examples run."""
    import doctest

    import dualdob.fleet.record as mod

    res = doctest.testmod(mod, verbose=False)
    assert res.attempted >= 3 and res.failed == 0


def test_a_units_reason_names_the_options_of_the_command_that_reruns_its_stage():
    """The CLI's fleet names a failed stage's options as the single-unit command does (``--force``
    of identify); through the API the field stays; the naming travels to workers by reference."""
    import pickle

    from dualdob.cli.optionnames import fleet_stage_names
    from dualdob.errors import SpecificationError
    from dualdob.fleet.unit import _one_line

    exc = SpecificationError.on(None, "Ga fit: systematic residuals; {force} writes the model anyway")
    assert _one_line(exc, "unit-tmp", "") == "Ga fit: systematic residuals; force writes the model anyway"
    assert _one_line(exc, "unit-tmp", "", fleet_stage_names("identify")) == (
        "Ga fit: systematic residuals; --force writes the model anyway")
    assert pickle.loads(pickle.dumps(fleet_stage_names)) is fleet_stage_names
