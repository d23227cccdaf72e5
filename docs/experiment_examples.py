"""Regenerate the walk-through of ``docs/experiment.md`` from real runs.

Run: ``.venv/bin/python docs/experiment_examples.py`` (about a minute). In a temporary folder it
designs excitations with ``dualdob excite``, plays them on the simulated reference platform with
``dualdob simulate sweep --excitation``, identifies the result with ``dualdob identify`` and plans
with ``dualdob excite --plan``, then replaces the text between ``<!-- walk:begin -->`` and
``<!-- walk:end -->`` of ``docs/experiment.md`` with the commands and their output. Nothing in that
section is typed by hand.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "experiment.md"
BEGIN, END = "<!-- walk:begin -->", "<!-- walk:end -->"

STEPS = [
    ("1. Design: a crest-optimised multisine of 60 log-spaced lines over 1-1000 Hz on a 1 Hz grid, 8 periods "
     "of 1 s, peak 1 V, in the four files.",
     "dualdob excite --band 1-1000Hz --df 1Hz --lines log:60 --periods 8 --amplitude 1 -o ms", None),
    ("The C header holds one period as float and as int16 codes of full scale PEAK:",
     None, ("ms.h", 24)),
    ("2. Try it on the simulated platform before the rig is touched (the skeleton's input is played open loop "
     "into the actuator; the accelerometer's response fills `output`):",
     "dualdob simulate sweep --excitation ms.h5 -o rig.h5 --seed 1", None),
    ("3. Identify: the periodic estimator takes the designed lines from the file (no detection), and the "
     "empty lines between them measure noise and distortion:",
     "dualdob identify rig.h5 -o model.json", None),
    ("4. Plan with that model as the prior: standard deviations after the design's periods, and the periods "
     "for 0.01 % on wn and 0.05 % on xi, under the platform's accelerometer noise:",
     "dualdob excite --band 1-1000Hz --df 1Hz --lines log:60 --periods 8 --plan model.json --target wn=0.01% "
     "--target xi=0.05% --formats h5 -o plan", None),
    ("5. Spend the same 8 s on the lines that carry the information (D-optimal for the prior's parameters):",
     "dualdob excite --band 1-1000Hz --df 1Hz --periods 8 --shape model.json --shape-rule d-optimal "
     "--plan model.json --target wn=0.01% --target xi=0.05% -o dopt", None),
    ("6. Nonlinear distortion: an odd-odd random-phase multisine (lines 4m+1 of a 1 Hz grid) at 12 V peak on "
     "an actuator that saturates at 10 V. Symmetric clipping is odd: the empty odd lines rise, the even ones "
     "stay at the noise.",
     "dualdob excite odd-odd --band 2-400Hz --df 1Hz --periods 6 --amplitude 12 -o oo --formats h5", None),
    ("", "dualdob simulate sweep --excitation oo.h5 --saturation -o sat.h5", None),
    ("", "dualdob identify sat.h5 -o sat.json", None),
    ("The same design without saturation: both kinds of empty line at the noise.",
     "dualdob simulate sweep --excitation oo.h5 -o lin.h5", None),
    ("", "dualdob identify lin.h5 -o lin.json", None),
    ("7. The velocity experiment (`v [rad/s] -> w`): design, simulate, identify `Gp~` (the reference "
     "platform's velocity object is of higher order than the lag and resonant forms; `--gp-form auto` passes "
     "over rational:3/1 and rational:4/2, whose leading numerator coefficient the data do not tell from 0, "
     "tries each with one zero fewer and stops at rational:4/1, within the noise), then plan its coefficients "
     "under the platform's gyro noise (the fit's `sd` beside the bound):",
     "dualdob excite --experiment velocity --band 1-100Hz --df 1Hz --lines log:40 --periods 8 --amplitude 0.5 "
     "-o vel --formats h5", None),
    ("", "dualdob simulate sweep --excitation vel.h5 -o vrig.h5 --seed 2", None),
    ("", "dualdob identify vrig.h5 -o vmodel.json", None),
    ("", "dualdob excite --experiment velocity --band 1-100Hz --df 1Hz --lines log:40 --periods 8 --amplitude 0.5 "
     "--plan vmodel.json --target a3=1% --formats h5 -o vplan", None),
]


def run(cmd: str, d: Path) -> str:
    args = shlex.split(cmd)
    p = subprocess.run([sys.executable, "-m", "dualdob", *args[1:]], cwd=d, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{cmd}: exit {p.returncode}\n{p.stderr}")
    return p.stdout.rstrip()


def main() -> None:
    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for text, cmd, show in STEPS:
            if text:
                parts.append(text + "\n")
            if cmd:
                parts.append(f"```\n$ {cmd}\n{run(cmd, d)}\n```\n")
            if show:
                name, n = show
                lines = (d / name).read_text().splitlines()
                body = [ln if len(ln) < 120 else ln[:117] + "..." for ln in lines[:n]]
                parts.append(f"```c\n/* first {n} lines of {name} */\n" + "\n".join(body) + "\n```\n")
    doc = DOC.read_text()
    a, b = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    DOC.write_text(doc[:a] + "\n" + "\n".join(parts) + doc[b:])
    print(f"wrote {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
