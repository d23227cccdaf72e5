"""Regenerate the worked examples of ``docs/identification.md`` from real runs.

Run: ``.venv/bin/python docs/identification_examples.py`` (about a minute; ``--twomass``: only the
motor bench's section). It writes, in a
temporary folder, the files a rig would hand over (a dualdob sweep of the reference platform from
``dualdob simulate sweep``, its acceleration experiment exported as UFF 58 FRF and time records
with pyuff, as MATLAB v5 and v7.3 files and as a stepped-sine CSV with its step table), runs each
``dualdob identify`` command on them and replaces the text between the markers
``<!-- examples:begin -->`` and ``<!-- examples:end -->`` of ``docs/identification.md`` with the
commands and their output. Nothing in that section is typed by hand.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "identification.md"
BEGIN, END = "<!-- examples:begin -->", "<!-- examples:end -->"
TM_BEGIN, TM_END = "<!-- twomass:begin -->", "<!-- twomass:end -->"
DUALDOB = [sys.executable, "-m", "dualdob"]


def make_files(d: Path) -> None:
    """The rig's files: every format holds the acceleration experiment of the same sweep."""
    import scipy.io

    from dualdob.sweepfile import read_sweep
    from dualdob.sysid.frf import estimate_frf
    from dualdob.sysid.matfile import write_mat73
    from dualdob.sysid.uff import write_uff_frf, write_uff_time

    for seed, name in ((0, "sweep.h5"), (1, "sweep2.h5")):
        subprocess.run([*DUALDOB, "simulate", "sweep", "--seed", str(seed), "-o", name], cwd=d, check=True,
                       capture_output=True)
    from dualdob.sweepfile import SweepFile, write_sweep

    write_sweep(d / "velocity2.h5", SweepFile({"velocity": read_sweep(d / "sweep2.h5").experiments["velocity"]}))
    e = read_sweep(d / "sweep.h5").experiments["acceleration"]
    steps = np.column_stack([e.step_freq, e.step_start, e.step_stop])
    np.savetxt(d / "accel.csv", np.column_stack([e.input, e.output]), delimiter=",", header="u_V,a_rad_s2",
               comments="", fmt="%.12g")
    np.savetxt(d / "steps.csv", steps, delimiter=",", header="freq_hz,start,stop", comments="", fmt="%.12g")
    scipy.io.savemat(d / "rig_v5.mat", {"u": e.input[:, None], "acc": e.output[:, None], "Fs": e.fs_hz, "steps": steps})
    E = estimate_frf(e)
    write_mat73(d / "rig_v73.mat", {"f": E.freq_hz, "H": E.H, "Hvar": E.variance})
    n = 16
    coh = np.abs(E.H) ** 2 / (np.abs(E.H) ** 2 + n * E.variance)
    write_uff_frf(d / "rig_frf.uff", E.freq_hz, E.H, binary=False, coherence=coh, label="a/u stepped sine")
    write_uff_time(d / "rig_time.uff", e.fs_hz, e.input, e.output, binary=True)


COMMANDS = [
    ("Sweep file (HDF5), default structures (Ga paper, Gp auto)", "dualdob identify sweep.h5"),
    ("Sweep file, the paper's Gp form", "dualdob identify sweep.h5 --gp-form lag2"),
    ("Sweep file, both structures chosen by the data", "dualdob identify sweep.h5 --ga-form auto"),
    ("Resonant Gp form with gain and dead time, from 2 Hz", "dualdob identify sweep.h5 --gp-form resonant --fit-gain "
                                                           "--fit-delay --band-gp 2-100Hz"),
    ("Validation on a second sweep (MATLAB compare / resid); structures chosen by its residual",
     "dualdob identify sweep.h5 --ga-form auto --validate sweep2.h5"),
    ("Two experiments merged", "dualdob identify --merge sweep.h5 sweep2.h5 --gp-form auto"),
    ("UFF 58: what the file holds", "dualdob identify --list rig_frf.uff rig_time.uff"),
    ("UFF 58 FRF record (ASCII) with its coherence record", "dualdob identify rig_frf.uff --record 0 --averages 16 "
                                                            "--sampling zoh --fs 5kHz"),
    ("UFF 58 time records (binary), stepped sine", "dualdob identify rig_time.uff --record 0,1 --excitation stepped-sine "
                                                   "--steps steps.csv --sampling zoh"),
    ("MATLAB v5 and v7.3: what the files hold", "dualdob identify --list rig_v5.mat rig_v73.mat"),
    ("MATLAB v5 time series, variables named", "dualdob identify rig_v5.mat --var output=acc --var fs=Fs "
                                               "--excitation stepped-sine --sampling zoh"),
    ("MATLAB v7.3 FRF (complex H and its variance)", "dualdob identify rig_v73.mat --sampling zoh --fs 5kHz"),
    ("Stepped-sine CSV read as broadband noise (H1 over the whole record, no step table)", "dualdob identify accel.csv --fs 5kHz "
                                                                           "--sampling zoh"),
    ("Stepped-sine CSV with its step table", "dualdob identify accel.csv --fs 5kHz --excitation stepped-sine "
                                             "--steps steps.csv --sampling zoh"),
    ("Bad input: record index out of range", "dualdob identify rig_frf.uff --record 4"),
    ("Bad input: the other experiment", "dualdob identify rig_frf.uff --experiment velocity"),
    ("Bad input: a missing MAT variable", "dualdob identify rig_v5.mat"),
    ("Bad input: validation data of another experiment", "dualdob identify accel.csv --fs 5kHz --excitation stepped-sine "
                                                         "--steps steps.csv --sampling zoh --validate velocity2.h5"),
    ("Bad input: the acceleration record fitted as the velocity object", "dualdob identify accel.csv --fs 5kHz "
                                                                         "--experiment velocity --gp-form lag2"),
    ("Bad input: a model file", "dualdob identify model.json"),
]


def run_all(d: Path) -> str:
    out = []
    env = {**os.environ, "COLUMNS": "200"}
    for title, cmd in COMMANDS:
        args = shlex.split(cmd)
        p = subprocess.run([*DUALDOB, *args[1:]], cwd=d, capture_output=True, text=True, env=env)
        text = (p.stdout + p.stderr).rstrip()
        status = "" if p.returncode == 0 else f"\n[exit status {p.returncode}]"
        out.append(f"**{title}**\n\n```\n$ {cmd}\n{text}{status}\n```\n")
    return "\n".join(out)


MAT = "--var input=iq_adx --var output=theta_mx --fs 2500 --excitation multisine --period 2500 --output-quantity angle"
TWOMASS = [
    ("Type A (every line 11-250 Hz), two-mass structure", f"dualdob identify MultisineTypeA.mat {MAT} --ga-form modes:1"),
    ("Type A, the lines not divided by a hold (the input is a measured current), structure chosen by the data",
     f"dualdob identify MultisineTypeA.mat {MAT} --sampling none --ga-form auto"),
    ("Type A, the two-mass structure with a lag and a dead time",
     f"dualdob identify MultisineTypeA.mat {MAT} --sampling none --ga-form modes:1+lag+delay"),
    ("Type A, written anyway", f"dualdob identify MultisineTypeA.mat {MAT} --sampling none --ga-form modes:1 --force"),
    ("Type B (odd-odd, 60 lines), structure chosen by the data",
     f"dualdob identify MultisineTypeB.mat {MAT} --sampling none --ga-form auto"),
]


def run_twomass(d: Path) -> str:
    """The motor bench of ``shared/data/real/fditools_twomass``: the nonparametric anti-resonance and
    resonance of :func:`tests.realdata.motor_bench_frf` (an estimator independent of dualdob's), the
    two records compared on their common lines, and identify's structures run on the MAT files."""
    sys.path.insert(0, str(ROOT))
    from tests.realdata import motor_bench_frf, real_data_dir

    src = real_data_dir() / "fditools_twomass"
    lines = ["Nonparametric estimate (period-averaged DFT at the excited lines, first period dropped; the "
             "angle FRF times (j w)^2):", ""]
    est = {}
    for tag in ("A", "B"):
        (d / f"MultisineType{tag}.mat").symlink_to(src / f"MultisineType{tag}.mat")
        f, H, v = est[tag] = motor_bench_frf(src / f"MultisineType{tag}.mat")
        below = f < 70
        lines.append(f"- type {tag}: {f.size} lines {f[0]:g}-{f[-1]:g} Hz; |H| dips at {f[below][np.argmin(np.abs(H[below]))]:g} Hz "
                     f"(anti-resonance) and peaks at {f[np.argmax(np.abs(H))]:g} Hz (resonance)")
    (fa, Ha, va), (fb, Hb, vb) = est["A"], est["B"]
    i = np.searchsorted(fa, fb)
    rel = np.abs(Ha[i] - Hb) / np.abs(Hb)
    z = np.abs(Ha[i] - Hb) / np.sqrt(va[i] + vb)
    lines.append(f"- on their {fb.size} common lines the two records differ by a median {100 * np.median(rel):.1f} % "
                 f"({np.median(z):.1f} times the standard deviation of the difference; each line's own relative sd: "
                 f"median {100 * np.median(np.sqrt(va) / np.abs(Ha)):.2f} % for A)")
    out = ["\n".join(lines) + "\n"]
    env = {**os.environ, "COLUMNS": "200"}
    for title, cmd in TWOMASS:
        p = subprocess.run([*DUALDOB, *shlex.split(cmd)[1:]], cwd=d, capture_output=True, text=True, env=env)
        status = "" if p.returncode == 0 else f"\n[exit status {p.returncode}]"
        out.append(f"**{title}**\n\n```\n$ {cmd}\n{(p.stdout + p.stderr).rstrip()}{status}\n```\n")
    return "\n".join(out)


def _replace(doc: str, begin: str, end: str, body: str) -> str:
    a, b = doc.index(begin) + len(begin), doc.index(end)
    return doc[:a] + "\n\n" + body + "\n" + doc[b:]


def main() -> None:
    """Both sections; ``--twomass`` only the motor bench's (it needs no simulated files)."""
    only_tm = "--twomass" in sys.argv[1:]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        if not only_tm:
            make_files(d)
            body = run_all(d)
        tm = run_twomass(d)
    doc = DOC.read_text() if only_tm else _replace(DOC.read_text(), BEGIN, END, body)
    DOC.write_text(_replace(doc, TM_BEGIN, TM_END, tm))
    print(f"wrote {DOC.relative_to(ROOT)}: {0 if only_tm else len(COMMANDS)} examples and {len(TWOMASS)} on the motor bench")


if __name__ == "__main__":
    main()
