"""Figures: the fit (like the paper's Fig. 9), the crawler, and the design studies (Figs. 10-12).

matplotlib with the Agg backend (no screen needed); people-friendly units on the axes (kV, °, mm).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from .actuator import Actuator  # noqa: E402
from .crawler import CrawlSpeed  # noqa: E402
from .curve import analyse  # noqa: E402
from .design import SWEEPS, PrestretchMap, curves, parameter_sweep  # noqa: E402
from .model import MODES  # noqa: E402

DEG = 180 / math.pi


def _finish(fig, ax, path: str | Path, xlabel: str, ylabel: str) -> Path:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ax.get_legend_handles_labels()[0]:  # nothing labelled (a crawler that never read): no empty legend
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def fit_figure(path: str | Path, volts, angles, sigmas, fitted: Actuator, title: str,
               samples: tuple[np.ndarray, np.ndarray] | None = None, observed_failure: float | None = None,
               material: str = "neo-hookean", curve_label: str = "fitted") -> Path:
    res = analyse(fitted, (), material)
    vf = res.failure.voltage
    grid = np.linspace(0, vf, 300, endpoint=False)
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=120)
    if samples is not None:
        ax.plot(samples[0] / 1e3, samples[1] * DEG, ".", ms=2, color="0.75", label="samples")
    ax.errorbar(np.asarray(volts) / 1e3, np.asarray(angles) * DEG, yerr=np.asarray(sigmas) * DEG, fmt="o", ms=4,
                capsize=2, color="C0", label="measured (level means ± 1σ)")
    ax.plot(grid / 1e3, analyse(fitted, grid, material).angle * DEG, "-", color="C3", label=f"model ({material}), {curve_label}")
    ax.plot([vf / 1e3], [res.failure.angle * DEG], "*", ms=14, color="C3", label=f"predicted failure ({res.failure_mode})")
    if observed_failure is not None:
        ax.axvline(observed_failure / 1e3, ls="--", color="0.4", lw=1, label="observed breakdown")
    ax.set_title(title, fontsize=9)
    return _finish(fig, ax, path, "voltage (kV)", "bending angle (°)")


def crawler_figure(path: str | Path, time, position, segment, speeds: list[CrawlSpeed], seg_of_freq: dict[float, int]) -> Path:
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    t, x, seg = (np.asarray(v) for v in (time, position, segment))
    for s in speeds:
        m = (seg == seg_of_freq[s.frequency]) & np.isfinite(x)
        ax.plot(t[m], (x[m] - x[m][0]) * 1e3, ".", ms=2,
                label=f"{s.frequency:g} Hz: {s.speed * 1e3:.2f} ± {s.speed_sigma * 1e3:.2f} mm/s, "
                      f"stride {s.stride * 1e3:.2f} mm")
    return _finish(fig, ax, path, "time (s)", "position (mm, from each segment's start)")


def hold_figure(path: str | Path, time, value, segment, level_of_segment: dict[int, float], ylabel: str) -> Path:
    """Each hold's reading against time from the hold's start (creep shows as a slope)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    t, x, seg = (np.asarray(v) for v in (time, value, segment))
    for k, level in sorted(level_of_segment.items()):
        m = (seg == k) & np.isfinite(x)
        if np.any(m):
            ax.plot(t[m] - t[m][0], x[m], ".", ms=2, label=f"{level / 1e3:.4g} kV")
    return _finish(fig, ax, path, "time in the hold (s)", ylabel)


def prestretch_figure(path: str | Path, pm: PrestretchMap) -> Path:
    r = pm.result
    fig, axs = plt.subplots(1, 3, figsize=(13, 4.0), dpi=110)
    ext = [pm.lam1p[0], pm.lam1p[-1], pm.lam2p[0], pm.lam2p[-1]]
    cmap = ListedColormap(["#8c564b", "#1f77b4", "#ff7f0e", "#ffbb78", "#2ca02c"])
    im = axs[0].imshow(r.mode, origin="lower", extent=ext, aspect="auto", cmap=cmap, vmin=-0.5, vmax=4.5,
                       interpolation="nearest")
    cb = fig.colorbar(im, ax=axs[0], ticks=range(5))
    cb.ax.set_yticklabels(MODES)
    axs[0].set_title("failure mode")
    im = axs[1].imshow(r.voltage / 1e3, origin="lower", extent=ext, aspect="auto")
    fig.colorbar(im, ax=axs[1], label="kV")
    axs[1].set_title("failure voltage (Fig. 10c)")
    im = axs[2].imshow(r.angle * DEG, origin="lower", extent=ext, aspect="auto")
    fig.colorbar(im, ax=axs[2], label="°")
    axs[2].set_title("maximum bending angle (Fig. 10d)")
    b = pm.boundary()
    for ax in axs:
        ax.plot(pm.lam1p, b, "k-", lw=1.5)
        ax.set_xlabel("λ1p")
        ax.set_ylabel("λ2p")
    fig.suptitle("black line: where loss of tension stops being the failure mode", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def sweep_figures(out_dir: str | Path, base: Actuator) -> tuple[Path, Path]:
    out = Path(out_dir)
    scale = {"spring_outer_radius": 1e3, "wire_diameter": 1e3}
    fig11, a11 = plt.subplots(2, 2, figsize=(10, 7.5), dpi=110)
    fig12, a12 = plt.subplots(2, 2, figsize=(10, 7.5), dpi=110)
    for ax11, ax12, (name, (label, values)) in zip(a11.flat, a12.flat, SWEEPS.items()):
        pick = values[np.linspace(0, values.size - 1, 5).astype(int)]
        for v, volts, th in curves(base, name, pick):
            ax11.plot(volts / 1e3, th * DEG, label=f"{label} = {v * scale.get(name, 1):.3g}")
        ax11.set_xlabel("voltage (kV)")
        ax11.set_ylabel("angle (°)")
        ax11.legend(fontsize=7)
        ax11.grid(alpha=0.3)
        r = parameter_sweep(base, name, values)
        x = values * scale.get(name, 1)
        ax12.plot(x, r.voltage / 1e3, "C0-")
        ax12.set_xlabel(label)
        ax12.set_ylabel("failure voltage (kV)", color="C0")
        tw = ax12.twinx()
        tw.plot(x, r.angle * DEG, "C3-")
        tw.set_ylabel("maximum angle (°)", color="C3")
        ax12.grid(alpha=0.3)
    fig11.suptitle("bending angle against voltage (Fig. 11)")
    fig12.suptitle("failure voltage and maximum angle (Fig. 12)")
    for f in (fig11, fig12):
        f.tight_layout()
    p11, p12 = out / "fig11_curves.png", out / "fig12_failure.png"
    fig11.savefig(p11)
    fig12.savefig(p12)
    plt.close(fig11)
    plt.close(fig12)
    return p11, p12
