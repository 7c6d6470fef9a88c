"""Helpers shared by the CLI commands."""

from __future__ import annotations

import json
import math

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

#: How ``--network KIND:k=v,...`` reads each parameter of :class:`beamswarm.network.NetworkSpec`.
_NETWORK_PARAMS = {"degree": int, "seed": int, "p": float, "mean_degree": float, "log_degree": float,
                   "radius": float, "file": str, "directed": lambda v: v.lower() in ("1", "true", "yes"),
                   "isolated": str}


def add_link_options(p, *, required: bool) -> None:
    """``--threshold TAU`` and ``--snr-db DB``, one meaning in every command: the outage threshold on
    the power factor and the SNR of the bit-error rate (``simulate``: optional extra checks at T;
    ``link``: the report is of them, so both are required)."""
    also = "" if required else "also check "
    p.add_argument("--threshold", type=float, default=None, metavar="TAU", required=required,
                   help=f"{also}the outage probability P(h < TAU) of the power factor h, 0 < TAU < 1")
    p.add_argument("--snr-db", type=float, default=None, metavar="DB", required=required,
                   help=("with --threshold: " if not required else "") + f"{also}the on-off keying bit-error rate at "
                        "the electrical SNR DB at perfect alignment (h = 1; snr = 10^(DB/10))")


def add_sampler_option(p) -> None:
    """``--sampler``, the engine's normal sampler, in every command that runs the engine."""
    from ..defaults import SAMPLER, SAMPLERS

    p.add_argument("--sampler", choices=SAMPLERS, default=SAMPLER,
                   help=f"normal sampler of the engine (default: {SAMPLER}, vectorised SFC64 lanes; sfc64: the "
                        "original scalar one, numpy's SFC64 raw stream); the two draw different numbers")


def network_spec(text: str):
    """An argparse type: ``KIND[:k=v,...]`` as a :class:`beamswarm.network.NetworkSpec`
    (``ring:degree=4``, ``erdos-renyi:mean_degree=8,seed=3``, ``complete``)."""
    import argparse
    from pathlib import Path

    from ..network import NetworkSpec

    kind, _, rest = text.partition(":")
    params = {}
    for item in filter(None, (v.strip() for v in rest.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or key not in _NETWORK_PARAMS:
            raise argparse.ArgumentTypeError(
                f"expected KIND[:k=v,...] with k one of {', '.join(_NETWORK_PARAMS)}, got {item!r} in {text!r}")
        try:
            params[key] = _NETWORK_PARAMS[key](value.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{key}: cannot read {value!r} in {text!r}") from None
    if "file" in params:
        params["file"] = Path(params["file"])
    try:
        return NetworkSpec(kind=kind.strip(), **params)
    except BeamswarmError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def to_jsonable(obj):
    """numpy scalars/arrays to plain Python; non-finite floats to None."""
    import numpy as np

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


def figure_path(path, flag: str = "--plot"):
    """Check where a figure will go, before any work: ``.png`` appended when there is no
    extension; refused in one line for a format matplotlib cannot write, a missing or unwritable
    folder, or a folder where the file should go. Returns the path to write."""
    import os
    from pathlib import Path

    from matplotlib.backend_bases import FigureCanvasBase

    if not str(path).strip():
        raise BeamswarmError(f"{flag}: expected a file name for the figure (e.g. figure.png), got {str(path)!r}")
    path = Path(path)
    if path.is_dir():
        raise BeamswarmError(f"{flag} {path}: is a folder; give a file name such as {path / 'figure.png'}")
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    kinds = FigureCanvasBase.get_supported_filetypes()
    ext = path.suffix[1:].lower()
    if ext not in kinds:
        raise BeamswarmError(f"{flag} {path}: unsupported figure format '.{ext}' (use one of "
                             f"{', '.join('.' + k for k in sorted(kinds))})")
    if ext == "pgf":
        import shutil

        import matplotlib

        tex = matplotlib.rcParams["pgf.texsystem"]
        if shutil.which(tex) is None:
            raise BeamswarmError(f"{flag} {path}: matplotlib writes .pgf through {tex}, which is not installed; "
                                 f"give another format (.pdf, .svg, .png)")
    folder = path.parent
    if path.is_dir():
        raise BeamswarmError(f"{flag} {path}: is a folder; give a file name such as {path / 'figure.png'}")
    if not folder.is_dir():
        raise BeamswarmError(f"{flag} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise BeamswarmError(f"{flag} {path}: folder {folder} is not writable")
    return path


def save_figure(fig, path, flag: str = "--plot") -> str:
    """Write ``fig`` to a path checked by :func:`figure_path`; the path written."""
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise BeamswarmError(f"{flag} {path}: cannot write ({exc.strerror or exc})") from None
    except (RuntimeError, ValueError) as exc:    # a backend that needs an external tool (LaTeX, Ghostscript)
        text = " ".join(str(exc).split())
        raise BeamswarmError(f"{flag} {path}: matplotlib cannot write this figure ({type(exc).__name__}: "
                             f"{text[:200]})") from None
    return str(path)


def out_folder(text: str, flag: str = "--out"):
    """An argparse type: a non-empty folder name (``--out ''`` would write into the working directory)."""
    import argparse
    from pathlib import Path

    if not str(text).strip():
        raise argparse.ArgumentTypeError(f"expected a folder name, got {text!r}")
    return Path(text)
