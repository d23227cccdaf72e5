"""`dualdob tune --disturbance-psd`: the jitter budget is printed and a reported-only row does not break the text."""

import json

from dualdob.psdfile import example_psd_path


def test_tune_with_a_psd_prints_the_budget(cli, tmp_path):
    out = tmp_path / "design.json"
    r = cli("tune", "--model", "platform", "--disturbance-psd", str(example_psd_path()), "--starts", "1", "-o", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert "jitter" in doc
    assert "LOS jitter [dB]" in r.stdout and "(reported, not bounded)" in r.stdout
    assert "jitter budget [urad RMS]" in r.stdout
