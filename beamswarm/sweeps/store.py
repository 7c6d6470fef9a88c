"""The sweep store: a folder that keeps every finished batch of a sweep, resumable and safe.

Layout of ``OUT``::

    sweep.json        the settings (plan, policy, the model's fingerprint)
    model.json        the model the sweep ran, exactly (what ``beamswarm plot`` uses)
    scenario.toml     a copy of the scenario file's text, when the sweep ran from one
    points/N<N>_b<b>.npz   one finished unit of work: its per-replicate arrays and its metadata
    sweep.csv         the table, one row per N whose batches are all finished
    .lock             held (flock) by the one process writing to OUT

A store is a small database:

* **one writer**: a second process that opens the same ``OUT`` is refused in one line naming
  the holder (pid, host, start time); the lock is the kernel's (``flock``), so it is released
  when its process dies, whatever the cause;
* **atomic writes**: every file is written under a unique temporary name in its folder,
  flushed to disk (``fsync``) and renamed over the final name, so a reader sees the old file or
  the new one, never a part; stray temporary files (a killed writer's) are ignored;
* **checked reads**: each batch records its own metadata (model fingerprint, policy, seed,
  N, batch, replicates, steps); a batch whose metadata disagrees with the sweep is refused, one
  that cannot be read is recomputed with a one-line warning;
* **nothing dropped**: the table lists every finished point of the folder, whatever
  ``agents`` list the latest run was given.

Floats in ``sweep.csv`` have 17 significant digits, so pandas reads them back bit for bit;
rerunning the same command resumes and ends with exactly the table of an uninterrupted run.
"""

from __future__ import annotations

import datetime
import json
import os
import socket
import tempfile
import time
import warnings
from dataclasses import fields
from pathlib import Path

import numpy as np

from ..defaults import SAMPLER
from ..errors import BeamswarmWarning
from .core import (BATCH_KEYS, COLUMNS, GRAPH_BATCH_KEYS, GRAPH_GAP_METHOD, ExactColumns, SweepError, SweepPlan,
                   check_plan_size, model_fingerprint, result_of, summarize_point)
from .execute import progress_bar, run_units

FORMAT = 2
FLOAT_FORMAT = "%.17g"
#: The columns of ``sweep.csv`` that hold text; every other one holds numbers.
TEXT_COLUMNS = ("policy", "gap_method")
_MODEL_ARRAYS = ("A", "B", "Gamma", "D", "D0", "Q", "Qbar", "Q_T", "Qbar_T", "R", "S", "S_T", "x0", "Sigma0", "C")


class SweepWarning(BeamswarmWarning):
    """A batch file could not be read, or holds arrays that are not a batch's, and is computed again."""


# ------------------------------------------------------------------ the model, exactly
def model_to_json(model) -> dict:
    """The model's fields as JSON values; floats round-trip exactly (``repr``). A time-varying model
    is its base model's fields and ``"schedules"``: per field its breakpoints ``t``, ``values`` and
    ``interpolation``."""
    from ..model.timevar import is_time_varying

    base = model.base if is_time_varying(model) else model
    out = {}
    for f in fields(base):
        v = getattr(base, f.name)
        out[f.name] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)
    if is_time_varying(model):
        out["schedules"] = {name: {"t": s.times.tolist(), "values": s.values.tolist(), "interpolation": s.interpolation}
                            for name, s in model.schedules.items()}
    return out


def model_from_json(data: dict):
    from ..model import LQModel, TimeVaryingLQModel

    kw = dict(data)
    schedules = kw.pop("schedules", None)
    if schedules is not None:
        return TimeVaryingLQModel(model_from_json(kw), {name: dict(s) for name, s in schedules.items()})
    for key in ("shared", "state_names"):
        kw[key] = tuple(kw.get(key, ()))
    for key in _MODEL_ARRAYS:
        kw[key] = np.asarray(kw[key], dtype=float)
    if kw["C"].size == 0:      # a model without a tracking-error output
        kw["C"] = None
    return LQModel(**kw)


# ------------------------------------------------------------------ files
def file_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` less the process's umask (read from
    ``/proc/self/status``, else by setting and restoring it)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a unique temporary file, fsync, and an atomic rename; the file
    gets the mode any new file gets (the umask's), not the temporary file's private 0600."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def batch_path(out: Path, N: int, b: int) -> Path:
    return Path(out) / "points" / f"N{N:07d}_b{b:04d}.npz"


#: What a folder of each kind holds at its top: a sweep's settings, a study's settings.
_KIND_FILES = {"sweep": "sweep.json", "study": "study.json"}


class Store:
    """An open sweep (or study) folder, locked for writing (use as a context manager).

    ``kind`` is ``"sweep"`` or ``"study"``: a sweep never writes into a study's folder nor a study
    into a sweep's (each refuses the other's files in one line). A run that fails before it wrote
    its settings removes the folders it created (no empty ``points/`` and ``.lock`` left behind).
    """

    def __init__(self, out, *, write: bool = True, kind: str = "sweep"):
        if not str(out).strip():
            raise SweepError(f"--out: expected a folder name, got {str(out)!r}")
        if kind not in _KIND_FILES:
            raise ValueError(f"kind: expected 'sweep' or 'study', got {kind!r}")
        self.out = Path(out)
        self.write = write
        self.kind = kind
        self._lock = None
        self._made = []

    # -- locking
    def __enter__(self):
        if self.write:
            self._check_kind()
            self._made = _prepare_folder(self.out)
            try:
                self._acquire()
            except BaseException:
                self._remove_made()
                raise
        return self

    def __exit__(self, exc_type, *exc):
        self._release()
        if exc_type is not None:
            self._remove_made()

    def _check_kind(self) -> None:
        """Refuse a folder that holds the other kind's files."""
        other = "study" if self.kind == "sweep" else "sweep"
        points = self.out / "points"
        if (self.out / _KIND_FILES[other]).exists():
            found = _KIND_FILES[other]
        elif points.is_dir() and other == "study" and any(p.is_dir() and p.name.startswith("p") for p in
                                                           points.iterdir()):
            found = "points/p<i>/ folders"
        elif points.is_dir() and other == "sweep" and any(points.glob("N*_b*.npz")):
            found = "points/N<N>_b<b>.npz batches"
        else:
            return
        raise SweepError(f"--out {self.out} holds a {other} ({found}); a {self.kind} needs a folder of its own: "
                         f"give another --out")

    def _remove_made(self) -> None:
        """Remove what this store created, if the run wrote nothing of its own there (its settings file)."""
        if not self._made or (self.out / _KIND_FILES[self.kind]).exists():
            return
        try:
            (self.out / ".lock").unlink(missing_ok=True)
            for folder in reversed(self._made):
                folder.rmdir()      # only empty folders go; anything else stays
        except OSError:
            pass
        self._made = []

    def _acquire(self):
        import fcntl

        path = self.out / ".lock"
        try:
            fh = open(path, "a+")
        except OSError as exc:
            raise SweepError(f"--out {self.out}: cannot create its lock file ({exc.strerror})") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ""
            for _ in range(50):   # the holder writes who it is right after taking the lock
                fh.seek(0)
                holder = fh.read().strip()
                if holder:
                    break
                time.sleep(0.02)
            fh.close()
            holder = holder or "another process"
            self._made = []    # the folder is the holder's now: removing its lock or folders would break its run
            raise SweepError(f"--out {self.out} is in use by another sweep ({holder}); wait for it to finish "
                             f"or give another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()} since "
                 f"{datetime.datetime.now().isoformat(timespec='seconds')}")
        fh.flush()
        self._lock = fh

    def _release(self):
        if self._lock is not None:
            import fcntl

            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    # -- the manifest
    def check_manifest(self, manifest: dict) -> dict:
        """Compare with ``sweep.json`` (if any): same settings required; returns the merged manifest."""
        path = self.out / "sweep.json"
        theirs = read_manifest(self.out) if path.exists() else None
        mine = dict(manifest)
        if theirs is not None:
            if "sampler" in mine:
                # a sweep.json written before the sampler was a setting: the default then (its batches
                # carry their own sampler, and one with another is computed again)
                theirs = {"sampler": SAMPLER, **theirs}
            keys = [k for k in mine if k not in ("agents", "scenario") and theirs.get(k) != mine[k]]
            if keys:
                diff = ", ".join(f"{k}: {theirs.get(k)!r} != {mine[k]!r}" for k in keys)
                raise SweepError(f"{self.out} holds a sweep with other settings ({diff}); use another --out folder")
            mine["agents"] = sorted(set(theirs.get("agents", [])) | set(mine["agents"]))
        return mine

    def write_text(self, name: str, text: str) -> None:
        atomic_write_bytes(self.out / name, text.encode())

    # -- batches
    def load_batch(self, N: int, b: int, expect: dict, n_states: int | None = None):
        """The batch's arrays, or None if it is missing, unreadable or not a batch's arrays (then with
        a one-line warning, and it is computed again)."""
        path = batch_path(self.out, N, b)
        if not path.exists():
            return None
        if not path.is_file():
            raise SweepError(f"{path}: expected a batch file, found a folder or other non-file")
        try:
            if path.stat().st_size > MAX_BATCH_BYTES:
                raise ValueError(f"larger than {MAX_BATCH_BYTES} bytes")
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            meta = json.loads(str(data.pop("meta")))
            if not isinstance(meta, dict):
                raise ValueError("its metadata is not a JSON object")
            graph = "gap_method" in data and str(data["gap_method"]) == GRAPH_GAP_METHOD
            missing = [k for k in (GRAPH_BATCH_KEYS if graph else BATCH_KEYS) if k not in data]
            if missing:
                raise KeyError(f"no {', '.join(missing)}")
        except Exception as exc:  # a truncated, empty or foreign file: recompute it
            reason = " ".join(f"{type(exc).__name__}: {exc}".split()).rstrip(":")
            warnings.warn(f"batch file {path} is unreadable ({reason}); computing it again", SweepWarning,
                          stacklevel=2)
            return None
        wrong = [k for k in expect if meta.get(k) != expect[k]]
        if wrong:
            diff = ", ".join(f"{k} {meta.get(k)!r} (this sweep: {expect[k]!r})" for k in wrong)
            raise SweepError(f"{path} was made with other settings: {diff}; give another --out folder")
        problem = batch_problem(data, replicates=expect.get("replicates"), steps=expect.get("steps"),
                                n_states=n_states)
        if problem:
            warnings.warn(f"batch file {path} does not hold a batch's arrays ({problem}); computing it again",
                          SweepWarning, stacklevel=2)
            return None
        return data

    def save_batch(self, N: int, b: int, data: dict, meta: dict) -> None:
        import io

        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta, sort_keys=True)), **data)
        atomic_write_bytes(batch_path(self.out, N, b), buf.getvalue())

    def write_table(self, table) -> None:
        self.write_text("sweep.csv", table.to_csv(index=False, float_format=FLOAT_FORMAT))


#: Largest batch file read (a batch of the largest default size is under 100 MB).
MAX_BATCH_BYTES = 1 << 30


def batch_problem(data: dict, *, replicates=None, steps=None, n_states=None) -> str | None:
    """What is wrong with a batch's arrays (None: nothing): every numeric array of float dtype and
    finite, one value per replicate (``replicates``) of the per-replicate ones, the save grid of
    ``steps + 1`` times, ``n_states`` components, an integer seed."""
    R = data["cost"].shape[0] if np.ndim(data.get("cost")) == 1 else replicates
    R = replicates if replicates is not None else R
    n = n_states if n_states is not None else (data["mean_T"].shape[-1] if np.ndim(data.get("mean_T")) == 2 else None)
    S = None if steps is None else int(steps) + 1
    want = {"cost": (R,), "twin_cost": (R,), "control_variate": (R,), "chaos_T": (R,), "mean_T": (R, n),
            "mean_avg": (S, n), "mean_second": (S, n, n), "save_times": (S,)}
    if "gap_method" in data and data["gap_method"].dtype.kind == "U" and str(data["gap_method"]) == GRAPH_GAP_METHOD:
        want = {k: v for k, v in want.items() if k in GRAPH_BATCH_KEYS}
    for key, shape in want.items():
        a = data[key]
        if a.dtype.kind != "f":
            return f"{key} has dtype {a.dtype}, expected float64"
        if a.ndim != len(shape) or any(w is not None and g != w for g, w in zip(a.shape, shape)):
            return f"{key} has shape {a.shape}, expected {tuple('?' if w is None else w for w in shape)}"
        if not np.all(np.isfinite(a)):
            return f"{key} has non-finite values"
    seed = data["seed"]
    if seed.ndim != 0 or seed.dtype.kind not in "iu":
        return f"seed has dtype {seed.dtype} and shape {seed.shape}, expected one integer"
    if "gap_method" in data and data["gap_method"].dtype.kind != "U":
        return f"gap_method has dtype {data['gap_method'].dtype}, expected a string"
    return None


def _prepare_folder(out: Path) -> list:
    """Create ``OUT`` and ``OUT/points``, or say in one line why not; the folders it created."""
    made = []
    for folder in (out, out / "points"):
        if folder.exists() and not folder.is_dir():
            raise SweepError(f"--out {out}: {folder} exists and is not a folder")
        missing = [f for f in (folder, *folder.parents) if not f.exists()]
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepError(f"--out {out}: cannot create {folder} ({exc.strerror})") from None
        made += reversed(missing)
    if not os.access(out, os.W_OK) or not os.access(out / "points", os.W_OK):
        raise SweepError(f"--out {out}: the folder is not writable")
    return made


def read_manifest(out) -> dict:
    path = Path(out) / "sweep.json"
    if not path.is_file():
        raise SweepError(f"{out} is not a sweep folder (no sweep.json)")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SweepError(f"{path} is unreadable ({exc}); it is not a sweep folder written by beamswarm") from None
    if not isinstance(data, dict) or "policy" not in data or "steps" not in data:
        raise SweepError(f"{path}: expected a JSON object with the sweep's settings, got {type(data).__name__}")
    return data


def _batch_meta(plan: SweepPlan, fingerprint: str, N: int, b: int, network=None) -> dict:
    """A batch's metadata; ``network`` is the sweep's network record (None: the complete graph)."""
    return {"model_sha256": fingerprint, "policy": plan.policy, "seed": plan.seed, "N": N, "batch": b,
            "replicates": plan.batch_replicates(b), "steps": plan.steps, "sampler": plan.sampler, "network": network}


def run_sweep(model, policy=None, *, n_agents, replicates, out, steps=None, rng=0, batch_size=None, threads=None,
              scenario_text=None, scenario_path=None, progress=None, executor=None, client=None, retries=0,
              network=None, sampler=SAMPLER, _after_batch=None, _delay=None):
    """Run (or resume) an N-sweep into the folder ``out``; returns its :class:`SweepResult`.

    The same as :func:`beamswarm.sweeps.sweep` (``executor=``, ``client=``, ``retries=`` as
    there), with every finished batch written to ``out/points`` as it arrives, whatever worker
    computed it, and the table ``out/sweep.csv`` rebuilt after each one; rerunning resumes, in
    this mode or any other (the batches are the same whoever computed them). Only this process
    writes to ``out``: workers need no access to it. ``scenario_text`` (and ``scenario_path``)
    record where the model came from; ``network`` is the interaction graph (as in
    :func:`beamswarm.sweeps.sweep`; recorded in ``sweep.json`` and in every batch). Every setting is
    validated before anything is created.
    """
    from ..defaults import simulation_steps
    from ..policy import NASH_POLICIES, default_policy, resolve_policy

    plan = SweepPlan.make(agents=n_agents, replicates=replicates, steps=simulation_steps(steps), rng=rng,
                          policy=default_policy(model) if policy is None else policy, batch_size=batch_size,
                          n_states=model.n, network=network, sampler=sampler)
    check_plan_size(model, plan)
    pol = plan.policy if plan.policy in NASH_POLICIES else resolve_policy(model, plan.policy)   # Nash: per N
    fingerprint = model_fingerprint(model)
    record = plan.network_record()
    manifest = {"format": FORMAT, "model_sha256": fingerprint, "scenario": None if scenario_path is None else
                str(scenario_path), **{f.name: getattr(plan, f.name) for f in fields(plan) if f.name != "network"},
                "network": record}
    manifest["agents"] = list(plan.agents)
    # everything that can fail before the folder is touched: the model's record, the exact limits
    model_text = json.dumps(model_to_json(model), allow_nan=False)
    exact = ExactColumns(model, pol, plan.steps, plan)
    with Store(out, kind="sweep") as store:
        manifest = store.check_manifest(manifest)
        every = SweepPlan.make(agents=manifest["agents"], replicates=plan.replicates, steps=plan.steps,
                               rng=plan.seed, policy=plan.policy, batch_size=plan.batch_size, network=plan.network,
                               sampler=plan.sampler)
        exact.plan = every
        check_plan_size(model, every)     # the points already in the folder are held too
        store.write_text("model.json", model_text)
        if scenario_text is not None:
            store.write_text("scenario.toml", scenario_text)
        store.write_text("sweep.json", json.dumps(manifest, indent=2))
        # a point's batches are held until it is complete, then only its row and mean paths (so the table
        # after each batch costs a row per point, not a pass over every batch so far)
        loaded, points = {}, {}

        def collect(N):
            if N not in points and all((N, b) in loaded for b in range(every.batches)):
                got = [loaded.pop((N, b)) for b in range(every.batches)]
                points[N] = summarize_point(N, got, every, exact)

        done = set()
        for N, b in every.units():
            data = store.load_batch(N, b, _batch_meta(every, fingerprint, N, b, record), n_states=model.n)
            if data is not None:
                loaded[(N, b)] = data
                done.add((N, b))
        for N in every.agents:
            collect(N)
        result = result_of(model, every, points)
        store.write_table(result.table)
        work = [(N, b) for N, b in plan.units() if (N, b) not in done]
        with progress_bar(len(work), progress) as bar:
            for N, b, data in run_units(model, pol, plan, work, executor=executor, client=client, retries=retries,
                                        threads=threads, _delay=_delay):
                bar.set_postfix_str(f"N={N} batch {b + 1}/{plan.batches}")
                if executor is not None or client is not None:
                    exact.precompute(plan.agents)    # here, while the workers run the other units
                store.save_batch(N, b, data, _batch_meta(plan, fingerprint, N, b, record))
                loaded[(N, b)] = data
                collect(N)
                result = result_of(model, every, points)
                store.write_table(result.table)
                bar.update(1)
                if _after_batch is not None:
                    _after_batch(N, b)
    return result


def load_sweep(out):
    """The table of a sweep folder as a DataFrame (checked: the sweep's columns, in order)."""
    import pandas as pd

    path = Path(out) / "sweep.csv"
    if not path.is_file():
        raise SweepError(f"no sweep table in {out} (expected {path})")
    try:
        table = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise SweepError(f"{path} is unreadable ({exc})") from None
    if list(table.columns) != COLUMNS:
        raise SweepError(f"{path}: expected the sweep columns {', '.join(COLUMNS[:3])}, ..., got "
                         f"{', '.join(map(str, table.columns[:5]))}{', ...' if len(table.columns) > 5 else ''}")
    for col in COLUMNS:
        if col in TEXT_COLUMNS:
            continue
        values = pd.to_numeric(table[col], errors="coerce")
        bad = values.isna() & table[col].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise SweepError(f"{path}: row {row + 2}, column {col}: expected a number, got {table[col].iloc[row]!r}; "
                             f"the table was altered (rerun the sweep to rebuild it)")
        table[col] = values
    return table


def open_sweep(out):
    """A finished or partial sweep folder as a :class:`SweepResult` (the table from ``sweep.csv``,
    the mean paths of the smallest N from its batches, ``eta`` from the stored model)."""
    from ..policy import resolve_policy
    from .core import SweepResult, pool_paths

    out = Path(out)
    manifest = read_manifest(out)
    table = load_sweep(out)
    try:
        model = model_from_json(json.loads((out / "model.json").read_text()))
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise SweepError(f"{out}/model.json is missing or unreadable ({exc}); it holds the model the sweep ran") \
            from None
    if model_fingerprint(model) != manifest.get("model_sha256"):
        raise SweepError(f"{out}/model.json does not match the fingerprint in sweep.json: the folder was altered")
    plan = SweepPlan.make(agents=manifest["agents"], replicates=manifest["replicates"], steps=manifest["steps"],
                          rng=manifest["seed"], policy=manifest["policy"], batch_size=manifest["batch_size"],
                          sampler=manifest.get("sampler", SAMPLER))
    paths = {}
    if len(table):
        from ..exact import exact_cost

        N = int(table["N"].min())   # the smallest N shows the fluctuations best
        store = Store(out, write=False)
        batches = [store.load_batch(N, b, _batch_meta(plan, manifest["model_sha256"], N, b, manifest.get("network")),
                                    n_states=model.n) for b in range(plan.batches)]
        if all(d is not None for d in batches):
            eta = exact_cost(model, resolve_policy(model, plan.policy, n_agents=N), n_agents=float("inf"),
                             steps=plan.steps).eta
            paths[N] = pool_paths(N, batches, eta)
    return SweepResult(table=table, plan=plan, state_names=tuple(model.state_names), paths=paths)


def write_figures(result, out, *, prefix: str = "") -> list:
    """Save the figures of ``result`` as PNGs in ``out``; returns their paths."""
    from ..plotting import plot_sweep

    import io

    out = Path(out)
    if not out.is_dir() or not os.access(out, os.W_OK):
        raise SweepError(f"{out}: not a writable folder for the figures")
    if len(result.table) == 0:
        raise SweepError(f"{out}: no finished point yet (the table has no rows); nothing to plot")
    import matplotlib.pyplot as plt

    paths = []
    for name, fig in plot_sweep(result).items():
        path = out / f"{prefix}{name}.png"
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        plt.close(fig)
        try:
            atomic_write_bytes(path, buf.getvalue())
        except OSError as exc:
            raise SweepError(f"{path}: cannot write the figure ({exc.strerror or exc})") from None
        paths.append(path)
    return paths


__all__ = ["run_sweep", "load_sweep", "open_sweep", "write_figures", "Store", "SweepWarning", "model_fingerprint",
           "model_to_json", "model_from_json", "atomic_write_bytes", "batch_path", "FLOAT_FORMAT"]
