"""The crawler from physics: the friction fit to the paper's speeds, the predictions around them,
the numerical error of a stride, and its cost, in one run.

    python bench/crawler_physics.py

Fits the two friction coefficients (analysis.crawler_model.fit_feet) for the shipped crawler bench
with tier 4's default branches, then prints speed, stride, chord swing and time off the ground at
2-30 Hz beside the paper's numbers and words, and the stride's numerical error: the shipped
resolution (1600 samples a cycle, Richardson-extrapolated) against 12800 a cycle. Then the
out-of-sample test: the coefficients fitted on two of the paper's three speeds, the third predicted,
and each fit's 25 Hz speed against the paper's words; that table goes to docs/benchmarks.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.crawler_model import DEFAULT_FEET, PAPER_SPEEDS, bending, fit_feet, stride  # noqa: E402
from analysis.dynamics import Viscoelastic  # noqa: E402
from lab.config import BENCHES, load_bench  # noqa: E402
from report import write_section  # noqa: E402

PAPER = dict(PAPER_SPEEDS)
WORDS = {5.0: "lower speed at low frequency (gravity and friction reduce the deformation)",
         25.0: "'oscillate severely with random moving direction rather than crawling forward'"}


def main() -> None:
    a = load_bench(BENCHES / "crawler.toml").actuator
    v = Viscoelastic()
    t0 = time.perf_counter()
    fit = fit_feet(a, v)
    t_fit = time.perf_counter() - t0
    f = fit.feet
    print(f"fit ({t_fit:.1f} s): mu_forward = {f.mu_forward:.5g}, mu_backward = {f.mu_backward:.5g}; rms misfit "
          f"{fit.rms_relative:.2%}; within {fit.tolerance:.0%} rms: mu_forward {fit.mu_forward_range[0]:.4g}-"
          f"{fit.mu_forward_range[1]:.4g}, mu_backward {fit.mu_backward_range[0]:.4g}-{fit.mu_backward_range[1]:.4g} "
          f"({len(fit.accepted)} grid points)")
    print(f"shipped DEFAULT_FEET: {DEFAULT_FEET}")
    print("\n| f (Hz) | paper (mm/s) | model (mm/s) | stride (mm) | chord swing (mm) | off the ground | "
          "numerical error of the stride | time per crawl |")
    print("|---|---|---|---|---|---|---|---|")
    for hz in (2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0):
        t0 = time.perf_counter()
        c = stride(bending(a, v, hz), f)
        dt = time.perf_counter() - t0
        fine = stride(bending(a, v, hz, per_cycle=12800), f)
        err = abs(c.stride - fine.stride) / abs(fine.stride)
        paper = f"{PAPER[hz] * 1e3:.1f}" if hz in PAPER else WORDS.get(hz, "")
        print(f"| {hz:g} | {paper} | {c.speed * 1e3:.2f} | {c.stride * 1e3:.3f} | {c.chord_swing * 1e3:.3f} | "
              f"{c.airborne:.0%} | {err:.1e} | {dt * 1e3:.0f} ms |")
    out_of_sample(a, v)


def out_of_sample(a, v) -> None:
    """Fit on two speeds, predict the third; and what each fit says at 25 Hz."""
    lines = ["| fitted on (Hz) | μ_f, μ_b | predicted at (Hz) | model (mm/s) | paper (mm/s) | error | "
             "model at 25 Hz (mm/s) |", "|---|---|---|---|---|---|---|"]
    errs = []
    for held, speed in PAPER_SPEEDS:
        train = tuple(p for p in PAPER_SPEEDS if p[0] != held)
        fit = fit_feet(a, v, train)
        pred = stride(bending(a, v, held), fit.feet).speed
        at25 = stride(bending(a, v, 25.0), fit.feet).speed
        errs.append(pred / speed - 1.0)
        lines.append(f"| {', '.join(f'{f:g}' for f, _ in train)} | {fit.feet.mu_forward:.4g}, "
                     f"{fit.feet.mu_backward:.4g} | {held:g} | {pred * 1e3:.2f} | {speed * 1e3:.1f} | "
                     f"{errs[-1]:+.0%} | {at25 * 1e3:.1f} |")
    rms = (sum(e * e for e in errs) / len(errs)) ** 0.5
    lines += ["", f"Out-of-sample rms error {rms:.0%}. The paper's robot at 25 Hz \"oscillates severely with "
              "random moving direction rather than crawling forward\"; a model that gives a forward speed there "
              "contradicts it. Missing physics (docs/model.md): the buckled spring's rest arch of the paper's "
              "crawler, the feet's own contact and rotation, stick and slip coefficients that differ."]
    print("\n" + "\n".join(lines))
    write_section("crawler_out_of_sample", "The crawler's friction fitted on two speeds, the third predicted",
                  "python bench/crawler_physics.py", lines)


if __name__ == "__main__":
    main()
