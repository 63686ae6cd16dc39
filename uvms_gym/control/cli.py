"""Argument checks and runners behind ``uvms-gym intervene``, ``valve-sweep`` and ``push-test``.

The handlers in :mod:`uvms_gym.cli` only parse; every check that names a field lives here, so
bad input fails before any planning with a one-line ``ValueError``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..fileio import atomic_write
from .configurations import CONFIGURATIONS

__all__ = ["check_args", "intervene_command", "valve_sweep_command", "push_test_command", "parse_frictions"]


def _finite(name: str, value, low: float | None = None, high: float | None = None, strict: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if low is not None and (v <= low if strict else v < low):
        raise ValueError(f"{name}: must be {'>' if strict else '>='} {low:g}, got {v:g}")
    if high is not None and v > high:
        raise ValueError(f"{name}: must be <= {high:g}, got {v:g}")
    return v


def check_args(configuration=None, w=None, valve_friction=None, episodes=None) -> None:
    """One-line ValueErrors naming the field: configuration, w in [0, 1], friction >= 0, episodes >= 1."""
    if configuration is not None and configuration not in CONFIGURATIONS:
        raise ValueError(f"configuration: expected one of {', '.join(CONFIGURATIONS)}, got {configuration!r}")
    if w is not None:
        _finite("w", w, 0.0, 1.0)
    if valve_friction is not None:
        _finite("valve-friction", valve_friction, 0.0)
    if episodes is not None and (int(episodes) != episodes or episodes < 1):
        raise ValueError(f"episodes: expected a positive integer, got {episodes!r}")


def parse_frictions(text: str | None) -> list[float] | None:
    """``"F1,F2,..."`` (N m, each >= 0) or None for the default levels."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    if not parts:
        raise ValueError(f"frictions: expected comma-separated numbers (N m), got {text!r}")
    return [_finite("frictions", p, 0.0) for p in parts]


def _write_json(out: dict, path: str | None) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(out, indent=1))  # never a truncated file


def intervene_command(args, command: str) -> dict:
    check_args(args.configuration, args.w, args.valve_friction, args.episodes)
    from .intervention import run_intervention

    out = run_intervention(
        spec=args.spec,
        episodes=args.episodes,
        seed=args.seed,
        configuration=args.configuration,
        valve_friction=args.valve_friction,
        w=args.w,
        frames_dir=args.frames,
        command=command,
    )
    _write_json(out, args.json)
    return out


def valve_sweep_command(args, command: str) -> dict:
    check_args(w=args.w, episodes=args.episodes)
    frictions = parse_frictions(args.frictions)
    from .intervention import sweep_plot, valve_sweep

    out = valve_sweep(
        spec=args.spec, episodes=args.episodes, seed=args.seed, frictions=frictions, w=args.w, command=command
    )
    _write_json(out, args.json)
    if args.plot:
        sweep_plot(out, args.plot)
    return out


def push_test_command(args, command: str) -> dict:
    check_args(args.configuration, args.w)
    from .intervention import push_test

    out = push_test(spec=args.spec, configuration=args.configuration, w=args.w, command=command)
    _write_json(out, args.json)
    return out
