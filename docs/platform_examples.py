"""Regenerate the worked examples of ``docs/platform.md`` and the bundled second platform.

Run: ``.venv/bin/python docs/platform_examples.py`` (about a minute; needs the shared real data,
``DUALDOB_REAL_DATA`` or ``shared/data/real`` beside a parent of this checkout). In a temporary
folder it

1. identifies the DaISy flexible robot arm (a real record) and writes a platform for it with
   ``dualdob platform init --from ... --design-loops``, then checks it;
2. estimates the FRF of the FdiTools motor bench (a real record: q-axis current -> motor
   angle, a motor driving a load through a flexible coupling) with dualdob's periodic estimator,
   fits the two-mass form ``K (s^2/wz^2 + 2 xz s/wz + 1) / ((s^2/wp^2 + 2 xp s/wp + 1)(Ta s + 1))``
   to the acceleration FRF by weighted least squares, and writes the gimbal platform
   ``dualdob/data/gimbal_platform.toml`` with ``platform init --ga ... --design-loops``;
3. runs the chain on it (check; simulate sweep, identify, tune, verify, export) and the bad inputs.

The text between ``<!-- examples:begin -->`` and ``<!-- examples:end -->`` of
``docs/platform.md`` is replaced by the commands and their output; nothing there is typed by hand.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "platform.md"
GIMBAL = ROOT / "dualdob" / "data" / "gimbal_platform.toml"
BEGIN, END = "<!-- examples:begin -->", "<!-- examples:end -->"
DUALDOB = [sys.executable, "-m", "dualdob"]


def real_data() -> Path:
    env = os.environ.get("DUALDOB_REAL_DATA")
    if env:
        return Path(env)
    for parent in ROOT.parents:
        cand = parent / "shared" / "data" / "real"
        if cand.is_dir():
            return cand
    raise SystemExit("shared/data/real not found; set DUALDOB_REAL_DATA")


def two_mass_fit(mat: Path) -> tuple[dict[str, float], str, list[str]]:
    """Fit of the motor bench's acceleration FRF (module docstring). Returns the parameters,
    Ga as an expression for ``--ga`` and the lines to show."""
    import scipy.io
    import scipy.optimize

    from dualdob.sweepfile import Experiment
    from dualdob.sysid.frf import estimate_frf

    d = scipy.io.loadmat(mat)
    fs, period = 2500.0, 2500
    u, th = d["iq_adx"].ravel()[period:], d["theta_mx"].ravel()[period:]      # first period: transient
    E = estimate_frf(Experiment("acceleration", fs, "multisine", input=u, output=th), period_samples=period)
    f = E.freq_hz
    keep = (f >= 11) & (f <= 250)                     # the excited lines of the Schroeder multisine A
    f, s = f[keep], 2j * np.pi * f[keep]
    H = E.H[keep] * s ** 2                            # angle -> acceleration: exact in periodic steady state
    sd = np.sqrt(E.variance[keep]) * np.abs(s) ** 2

    def model(x: np.ndarray) -> np.ndarray:
        K, fz, xz, fp, xp, Ta = x
        wz, wp = 2 * np.pi * fz, 2 * np.pi * fp
        return K * (s ** 2 / wz ** 2 + 2 * xz * s / wz + 1) / ((s ** 2 / wp ** 2 + 2 * xp * s / wp + 1) * (Ta * s + 1))

    def res(x: np.ndarray) -> np.ndarray:
        r = (model(x) - H) / sd
        return np.r_[r.real, r.imag]

    lo_i, hi_i = int(np.argmin(np.abs(H))), int(np.argmax(np.abs(H)))
    x0 = [float(np.abs(H[0])), f[lo_i], 0.05, f[hi_i], 0.03, 1e-4]     # start: anti-resonance / resonance lines
    sol = scipy.optimize.least_squares(res, x0, bounds=([1, 5, 1e-4, 5, 1e-4, 0], [1e5, 500, 1, 500, 1, 5e-3]),
                                       x_scale="jac")
    K, fz, xz, fp, xp, Ta = sol.x
    rel = np.abs(model(sol.x) - H) / np.abs(H)
    par = {"K": K, "fz": fz, "xz": xz, "fp": fp, "xp": xp, "Ta": Ta}
    wz, wp = 2 * np.pi * fz, 2 * np.pi * fp
    expr = (f"{K:.5g} (s^2/{wz:.5g}^2 + {2 * xz / wz:.4g} s + 1) / "
            f"((s^2/{wp:.5g}^2 + {2 * xp / wp:.4g} s + 1)({Ta:.4g} s + 1))")
    lines = [f"FRF: {E.method}, {f.size} lines 11-250 Hz of {mat.name} (iq_adx -> theta_mx, times (j w)^2)",
             f"two-mass fit: K = {K:.4g} rad/s^2/A, anti-resonance {fz:.4g} Hz (xi {xz:.3g}), "
             f"resonance {fp:.4g} Hz (xi {xp:.3g}), Ta = {1e6 * Ta:.3g} us",
             f"relative misfit |fit - FRF|/|FRF|: median {np.median(rel):.3f}, 90th percentile {np.quantile(rel, 0.9):.3f}, "
             f"max {rel.max():.3f} (at {f[int(np.argmax(rel))]:.0f} Hz, the anti-resonance)"]
    return par, expr, lines


def run(d: Path, cmd: str, title: str) -> str:
    env = {**os.environ, "COLUMNS": "200"}
    args = shlex.split(cmd)
    p = subprocess.run([*DUALDOB, *args[1:]], cwd=d, capture_output=True, text=True, env=env)
    text = (p.stdout + p.stderr).rstrip()
    status = "" if p.returncode == 0 else f"\n[exit status {p.returncode}]"
    return f"**{title}**\n\n```\n$ {cmd}\n{text}{status}\n```\n"


def main() -> None:
    real = real_data()
    out: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        shutil.copy(real / "daisy_robot_arm" / "robot_arm.dat", d)
        out.append("### A. A rig with a model and no controllers yet: the DaISy flexible robot arm\n")
        out.append(run(d, "dualdob identify robot_arm.dat --fs 100 --excitation multisine --period 1024 --band-ga 5-7Hz "
                          "--sampling none -o arm.json",
                       "Identify Ga~ from the real record (fs assumed 100 Hz, as in the README; its input is a measured "
                       "torque, not a held command, so no hold: --sampling none)"))
        out.append(run(d, "dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 "
                          "--design-loops -o arm.toml", "Write the platform, designing Ca, Cv, Cp"))
        out.append(run(d, "dualdob platform check arm.toml", "Check it"))
        out.append(run(d, "dualdob tune --model platform --platform arm.toml -o arm_design.json",
                       "Tune the dual DOB on it (the platform's own models)"))

        out.append("### B. The bundled gimbal: a motor with a flexible load, from the motor bench\n")
        _, expr, lines = two_mass_fit(real / "fditools_twomass" / "MultisineTypeA.mat")
        out.append("**The two-mass Ga~ from the real record** (`docs/platform_examples.py`, `two_mass_fit`)\n\n```\n"
                   + "\n".join(lines) + f"\nGa~ = {expr}\n```\n")
        desc = ("Gimbal: motor with a flexible load (two-mass Ga fitted to the FdiTools motor bench, MultisineTypeA.mat, "
                "iq_adx -> theta_mx; u is the current command, 1 A/V); loops by platform init --design-loops")
        init = (f"dualdob platform init --ga {shlex.quote(expr)} --fast-hz 2kHz --ccd-hz 50 --ccd-latency-frames 1 "
                f"--design-loops --name gimbal --description {shlex.quote(desc)} -o gimbal_platform.toml")
        out.append(run(d, init, "Write the gimbal platform (2 kHz / 50 Hz, 1 frame of CCD latency)"))
        shutil.copy(d / "gimbal_platform.toml", GIMBAL)
        for cmd, title in [
            ("dualdob platform check gimbal_platform.toml", "Check it"),
            ("dualdob simulate sweep --platform gimbal_platform.toml -o gimbal_sweep.h5",
             "Simulate the two experiments on it (the default ranges follow the rate: 1-400 Hz and 1-40 Hz at 2 kHz)"),
            ("dualdob identify gimbal_sweep.h5 --platform gimbal_platform.toml --ga-form auto -o gimbal_model.json",
             "Identify (the two-mass structure with its lag: --ga-form auto chooses it)"),
            ("dualdob tune --model gimbal_model.json --platform gimbal_platform.toml -o gimbal_design.json", "Tune"),
            ("dualdob verify gimbal_design.json --platform gimbal_platform.toml", "Verify in the multi-rate simulation"),
            ("dualdob export gimbal_design.json --platform gimbal_platform.toml -o gimbal_coeffs.h", "Export"),
        ]:
            out.append(run(d, cmd, title))

        out.append("### C. A model identified on another platform\n")
        subprocess.run([*DUALDOB, "simulate", "sweep", "-o", "ref_sweep.h5"], cwd=d, check=True, capture_output=True)
        subprocess.run([*DUALDOB, "identify", "ref_sweep.h5", "-o", "ref_model.json"], cwd=d, check=True, capture_output=True)
        out.append(run(d, "dualdob tune --model ref_model.json --platform gimbal_platform.toml -o x.json",
                       "The reference rig's model with the gimbal's controllers"))

        out.append("### D. Bad input\n")
        for cmd, title in [
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 "
             "--ca '107 (0.0003 s + 1' --cv '[1, 2] / [1, 0]' --cp 5 -o bad.toml", "A controller that does not parse"),
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 "
             "--ca 's^2/(s + 1)' --cv '10/s' --cp 5 -o bad.toml", "An improper controller"),
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 "
             "--ca '10/(s - 1)' --cv '10/s' --cp 5 -o bad.toml", "An unstable controller"),
            ("dualdob platform init --ga '2/(s^2 - 3 s + 100)' --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 "
             "--design-loops -o bad.toml", "An unstable plant"),
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 60 --ccd-latency-frames 1 --design-loops "
             "-o bad.toml", "Rates that are not whole multiples"),
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 8 --design-loops "
             "-o bad.toml", "More frames of latency than the position loop allows"),
            ("dualdob platform init --from arm.json --fast-hz 1kHz --ccd-hz 50 --ccd-latency-frames 1 --design-loops "
             "--crossover-p 8Hz -o bad.toml", "A crossover above a tenth of its loop's rate"),
        ]:
            out.append(run(d, cmd, title))
    body = "\n".join(out)
    doc = DOC.read_text()
    a, b = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    DOC.write_text(doc[:a] + "\n\n" + body + "\n" + doc[b:])
    print(f"wrote {DOC.relative_to(ROOT)} and {GIMBAL.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
