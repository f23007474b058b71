"""The model commands' shared inputs: number lists, the Maxwell branches, and an actuator or bench file.

Used by `lab model` (lab.commands.model_cmd), its scene tiers (lab.commands.scene_tier) and `lab fit`.
"""

from __future__ import annotations

import math

from analysis.actuator import load_actuator
from analysis.errors import InputError


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"{what}: comma-separated numbers, got {text!r}") from None


def viscoelastic_from(args, inertia: float = 1.0):
    """The Maxwell branches (and end cap) of --modulus-ratios, --relaxation-times, --end-cap-mass,
    checked here so that a bad list is exit 2 before anything runs."""
    from analysis.dynamics import Viscoelastic

    betas = _floats(args.modulus_ratios, "--modulus-ratios")
    taus = _floats(args.relaxation_times, "--relaxation-times")
    cap = getattr(args, "end_cap_mass", 2e-3)
    if len(betas) != len(taus) or any(not (t > 0 and math.isfinite(t)) for t in taus) \
            or any(not (b >= 0 and math.isfinite(b)) for b in betas) or not (cap >= 0 and math.isfinite(cap)):
        raise InputError("--relaxation-times and --modulus-ratios: one τ > 0 per ratio >= 0; --end-cap-mass >= 0, "
                         f"got {args.relaxation_times!r}, {args.modulus_ratios!r}, {cap!r}")
    return Viscoelastic(betas, taus, end_cap_mass=cap, inertia=inertia)


def actuator_and_bench(path: str):
    """(the actuator, the bench config or None): a bench file's (one with a [bench] table), else an
    actuator file's [actuator]."""
    import tomllib
    from pathlib import Path

    try:
        is_bench = "bench" in tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        is_bench = False  # load_actuator says what is wrong with it
    if is_bench:
        from lab.config import load_bench

        cfg = load_bench(path)
        return cfg.actuator, cfg
    return load_actuator(path), None
