"""Helpers shared by the CLI commands."""

from __future__ import annotations

import json
import math

import numpy as np

from ..errors import BeamswarmError


def int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum``; ``what`` names it in the error."""
    import argparse

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    return parse


positive_int = int_at_least(1, "a positive integer")
non_negative_int = int_at_least(0, "a non-negative integer")


def to_jsonable(obj):
    """numpy scalars/arrays to plain Python; non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dump_json(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)


def load(path):
    from ..model.scenario import load_scenario

    try:
        return load_scenario(path)
    except OSError as exc:  # pragma: no cover - load_scenario already maps these
        raise BeamswarmError(f"cannot read scenario {path}: {exc}") from exc
