"""Regenerate the closed-loop section of ``docs/identification.md``: H1 against ``S_yr/S_ur``.

Run: ``.venv/bin/python docs/identification_closed_loop.py`` (a few seconds). It simulates the
reference platform's acceleration loop closed by its own ``Ca`` (``dualdob.sysid.loopsim``: 20 s at
5 kHz, a band-passed noise reference of 1 rad/s^2 rms, white accelerometer noise), estimates
``Ga`` by H1 and by the indirect estimate, compares both with the true discrete plant and with
the limit H1 tends to (``G - rho (G + 1/C)``), writes ``docs/identification_closed_loop.png`` and
replaces the text between ``<!-- closed-loop:begin -->`` and ``<!-- closed-loop:end -->`` of
``docs/identification.md``. Nothing in that section is typed by hand.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.signal

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "identification.md"
PNG = ROOT / "docs" / "identification_closed_loop.png"
BEGIN, END = "<!-- closed-loop:begin -->", "<!-- closed-loop:end -->"
FS = 5000.0
BAND = (2.0, 300.0)


def run(noise_sd: float, seed: int) -> dict:
    from dualdob.discretize import discretize_zoh
    from dualdob.platform import load_platform
    from dualdob.sysid.closedloop import indirect_frf
    from dualdob.sysid.frf import estimate_frf
    from dualdob.sysid.loopsim import closed_loop_record, h1_closed_loop_bias
    from dualdob.sysid.synthetic import discrete_truth

    P = load_platform()
    e = closed_loop_record(P.Ga, P.Ca, fs_hz=FS, duration_s=20, reference_sd=1.0, noise_sd=noise_sd, seed=seed)
    sos = scipy.signal.butter(4, [0.5, 500], btype="bandpass", fs=FS, output="sos")
    B2 = np.mean(np.abs(scipy.signal.sosfreqz(sos, worN=1 << 15, fs=FS)[1]) ** 2)
    out = {}
    for X in (indirect_frf(e, coherence_min=0), estimate_frf(replace(e, reference=None), coherence_min=0)):
        m = (X.freq_hz >= BAND[0]) & (X.freq_hz <= BAND[1])
        f = X.freq_hz[m]
        G = discrete_truth(P.Ga, FS, f)
        C = discretize_zoh(P.Ca, FS).response(f)
        q = noise_sd**2 / (np.abs(scipy.signal.sosfreqz(sos, worN=f, fs=FS)[1]) ** 2 / B2)
        lim = h1_closed_loop_bias(G, C, q)
        v = X.variance[m]
        out[X.method] = {"f": f, "H": X.H[m], "G": G, "lim": lim, "C": C,
                         "median_rel": float(np.median(np.abs(X.H[m] / G - 1))),
                         "z_truth": float(np.mean(np.abs(X.H[m] - G) ** 2 / v)),
                         "z_limit": float(np.mean(np.abs(X.H[m] - lim) ** 2 / v))}
    return out


def figure(res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = res["indirect"], res["h1"]
    fig, ax = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax[0].loglog(a["f"], np.abs(a["G"]), "k-", lw=2, label="true G (discrete)")
    ax[0].loglog(b["f"], np.abs(b["H"]), ".", color="tab:red", ms=3, label="H1 = S_uy/S_uu")
    ax[0].loglog(b["f"], np.abs(b["lim"]), "-", color="tab:red", lw=1, label="H1's limit G - rho (G + 1/C)")
    ax[0].loglog(a["f"], np.abs(a["H"]), ".", color="tab:blue", ms=3, label="indirect S_yr/S_ur")
    ax[0].loglog(a["f"], np.abs(1 / a["C"]), "--", color="gray", lw=1, label="1/|C|")
    ax[0].set_ylabel("|Ga| [rad/s^2 / V]")
    ax[0].legend(fontsize=7)
    ax[1].semilogx(b["f"], 100 * np.abs(b["H"] / b["G"] - 1), ".", color="tab:red", ms=3, label="H1")
    ax[1].semilogx(a["f"], 100 * np.abs(a["H"] / a["G"] - 1), ".", color="tab:blue", ms=3, label="indirect")
    ax[1].set_ylabel("|H/G - 1| [%]")
    ax[1].set_xlabel("frequency [Hz]")
    ax[1].legend(fontsize=7)
    ax[0].set_title("closed acceleration loop, sensor noise = reference (1 rad/s^2 rms each)", fontsize=9)
    fig.tight_layout()
    fig.savefig(PNG, dpi=90)


def main() -> None:
    lines = ["Produced by `.venv/bin/python docs/identification_closed_loop.py` (reference platform, acceleration",
             "loop closed by `Ca` at 5 kHz, 20 s, reference 1 rad/s^2 rms band-passed 0.5-500 Hz, seeds 0-3;",
             f"statistics over the lines of {BAND[0]:g}-{BAND[1]:g} Hz; `z` is the mean of |H - X|^2 / var(H), 1 when H",
             "scatters around X as its own variance says):", "",
             "| sensor noise rms | estimate | median \\|H/G - 1\\| | z against G | z against H1's limit |",
             "|---|---|---|---|---|"]
    keep = None
    for noise in (0.1, 0.3, 1.0):
        agg: dict[str, list] = {"h1": [], "indirect": []}
        for seed in range(4):
            r = run(noise, seed)
            if noise == 1.0 and seed == 0:
                keep = r
            for k in agg:
                agg[k].append((r[k]["median_rel"], r[k]["z_truth"], r[k]["z_limit"]))
        for k, name in (("h1", "H1"), ("indirect", "S_yr/S_ur")):
            a = np.array(agg[k])
            lines.append(f"| {noise:g} rad/s^2 | {name} | {100 * a[:, 0].mean():.1f} % | {a[:, 1].mean():.2f} "
                         f"(sd {a[:, 1].std():.2f}) | {a[:, 2].mean():.2f} |")
    lines += ["", "![H1 against S_yr/S_ur on a closed-loop record](identification_closed_loop.png)"]
    figure(keep)
    text = DOC.read_text()
    i, j = text.index(BEGIN) + len(BEGIN), text.index(END)
    DOC.write_text(text[:i] + "\n" + "\n".join(lines) + "\n" + text[j:])
    print("\n".join(lines))


if __name__ == "__main__":
    main()
