"""``--plot fit.png``: Bode magnitude and phase of the data (with 2-sigma bars) and the fits, and residuals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dualdob.discretize import zoh_frequency_response
from dualdob.plotting import new_figure, phase_deg, save_figure

__all__ = ["fit_figure", "plot_fit"]


def plot_fit(path: str | Path, ident: Any) -> None:
    """Write the fit figure of an :class:`~dualdob.sysid.Identification` to ``path`` (atomically)."""
    save_figure(fit_figure(ident.model), path)


def fit_figure(model: Any) -> Any:
    """Bode magnitude/phase of the measured FRFs (2-sigma bars) and fits, and the residuals,
    of a :class:`~dualdob.modelfile.ModelFile`; one column per model with an FRF."""
    models = [(n, m) for n, m in (("Ga", model.Ga), ("Gp", model.Gp)) if m is not None and m.frf is not None]
    fig, axes = new_figure(3, max(1, len(models)), figsize=(6.0 * max(1, len(models)), 9.0))
    axes = np.asarray(axes).reshape(3, -1)
    for j, (name, m) in enumerate(models):
        f = np.asarray(m.frf.freq_hz)
        H = np.asarray(m.frf.H)
        fd = np.geomspace(f[0], f[-1], 400)
        fs = m.quality.get("sampling_hz") if isinstance(m.quality, dict) else None

        def resp(ff: np.ndarray) -> np.ndarray:
            w = 2 * np.pi * ff
            if fs:   # the fit was to the zero-order-hold sampled response: compare like with like
                return zoh_frequency_response(m.tf, w, fs)
            return m.tf.freqresp(w) * np.exp(-1j * w * m.delay_s)

        G, Gl = resp(fd), resp(f)
        sd = np.sqrt(m.frf.variance) if m.frf.variance is not None else np.zeros(f.size)
        mag = np.abs(H)
        lo = 20 * np.log10(np.maximum(mag - 2 * sd, mag * 1e-3))
        hi = 20 * np.log10(mag + 2 * sd)
        ax = axes[0, j]
        ax.errorbar(f, 20 * np.log10(mag), yerr=[20 * np.log10(mag) - lo, hi - 20 * np.log10(mag)], fmt=".",
                    ms=3, color="k", label="measured (2 sigma)")
        ax.semilogx(fd, 20 * np.log10(np.abs(G)), color="tab:red", label=f"fit {name}~" + (f" (ZOH at {fs:g} Hz)" if fs else ""))
        ax.set_ylabel("magnitude [dB]")
        ax.set_title(f"{name}: {m.form}", fontsize=8)
        ax.legend(fontsize=8)
        ax = axes[1, j]
        ph_err = np.degrees(np.minimum(sd / np.maximum(mag, 1e-300), 1.0)) * 2
        ph_fit = phase_deg(G)      # unwrapped: no -180/+180 jump where the delay's phase passes it
        ax.errorbar(f, phase_deg(H, reference=np.interp(f, fd, ph_fit)), yerr=ph_err, fmt=".", ms=3, color="k")
        ax.semilogx(fd, ph_fit, color="tab:red")
        ax.set_ylabel("phase [deg]")
        ax = axes[2, j]
        ax.semilogx(f, np.abs(H - Gl) / np.abs(Gl), ".", color="tab:blue", label="|H - G| / |G|")
        ax.semilogx(f, 2 * sd / np.abs(Gl), "-", color="0.5", label="2 sigma / |G|")
        ax.set_yscale("log")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("relative residual")
        ax.legend(fontsize=8)
        for a in axes[:, j]:
            a.set_xscale("log")
            a.grid(True, which="both", alpha=0.3)
    return fig
