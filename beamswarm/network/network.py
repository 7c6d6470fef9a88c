"""The interaction network: who each transceiver sees, and with what weight.

Agent ``k`` replaces the all-others mean by the weighted mean of its neighbours,

.. math::  \\bar x^{-k} = \\sum_j W_{kj} x^j, \\qquad W = \\Delta^{-1} A,\\quad
           \\Delta = \\mathrm{diag}(A\\mathbf 1),

with ``A`` a nonnegative adjacency (``A_kj > 0``: k sees j) and ``W`` its row normalisation
(rows sum to 1). The complete graph ``A = 11' - I`` is today's model, ``W = (11' - I)/(N-1)``;
a :class:`Network` of kind ``"complete"`` stores no matrix (the engine keeps its O(N)
leave-one-out path and the exact theory its closed form).

:class:`NetworkSpec` is a family (``kind`` with its parameters and the graph's seed): it
draws the graph at any ``N`` from ``(seed, N)`` (:meth:`NetworkSpec.build`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from . import _families as fam

KINDS = ("complete", "ring", "random-regular", "erdos-renyi", "geometric", "file", "adjacency")
#: What an agent with no neighbour does: ``"error"`` (refuse the graph) or ``"self"`` (it sees
#: its own state: a self-loop of weight 1).
ISOLATED = ("error", "self")


@dataclass(frozen=True, repr=False)
class Network:
    """An interaction graph on ``N`` agents with row-normalised weights.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS` (``"adjacency"`` for a matrix given in Python).
    n_agents : int
        ``N``.
    adjacency : scipy.sparse.csr_matrix or None
        ``A`` (N, N), nonnegative, zero diagonal except the self-loops of isolated agents;
        None for the complete graph.
    label : str
        The family and its parameters, for messages (``"ring(degree=2)"``).
    seed : int or None
        The graph's own seed (random families).
    isolated : str
        :data:`ISOLATED`.
    positions : ndarray (N, 2) or None
        Agent positions of a geometric graph.

    Attributes
    ----------
    weights : scipy.sparse.csr_matrix or None
        ``W = Delta^{-1} A`` (sorted indices, float64); None for the complete graph.
    degrees : ndarray (N,)
        Number of neighbours of each agent, self-loops not counted (``N - 1`` on the complete
        graph).
    symmetric : bool
        ``A = A'`` (undirected): the exact theory's modal method applies.
    """

    kind: str
    n_agents: int
    adjacency: object = None
    label: str = ""
    seed: int | None = None
    isolated: str = "error"
    positions: np.ndarray | None = field(default=None)
    weights: object = field(init=False, default=None)
    degrees: np.ndarray = field(init=False, default=None)
    symmetric: bool = field(init=False, default=True)

    def __post_init__(self):
        N = int(self.n_agents)
        if N < 2:
            raise ModelError(f"network: expected at least 2 agents, got {self.n_agents!r}")
        object.__setattr__(self, "n_agents", N)
        if not self.label:
            object.__setattr__(self, "label", self.kind)
        if self.isolated not in ISOLATED:
            raise ModelError(f"network '{self.label}': isolated must be one of {', '.join(ISOLATED)}, "
                             f"got {self.isolated!r}")
        if self.kind == "complete":
            deg = np.full(N, N - 1, dtype=np.int64)
            deg.setflags(write=False)
            object.__setattr__(self, "degrees", deg)
            return
        A = sp.csr_matrix(self.adjacency, dtype=float)
        if A.shape != (N, N):
            raise ModelError(f"network '{self.label}': adjacency has shape {A.shape}, expected ({N}, {N})")
        A.sum_duplicates()
        A.eliminate_zeros()
        if A.nnz and (not np.all(np.isfinite(A.data)) or A.data.min() < 0.0):
            raise ModelError(f"network '{self.label}': adjacency weights must be finite and nonnegative")
        diag = A.diagonal()
        deg = np.diff(A.indptr)
        lonely = np.flatnonzero(deg - (diag != 0) == 0)
        if diag.any():
            loops = np.flatnonzero(diag)
            if self.isolated != "self" or np.setdiff1d(loops, lonely).size or not np.all(diag[loops] == 1.0):
                raise ModelError(f"network '{self.label}': agent {int(loops[0])} sees itself (a self-loop); "
                                 f"the neighbour mean excludes the agent (only isolated = \"self\" adds one)")
        if lonely.size:
            if self.isolated == "error":
                k = int(lonely[0])
                more = f" (and {lonely.size - 1} more)" if lonely.size > 1 else ""
                raise ModelError(f"network '{self.label}' at N={N}: agent {k}{more} has no neighbour; set "
                                 f"isolated = \"self\" in [network] to let it see its own state")
            A = (A + sp.csr_matrix((np.ones(lonely.size), (lonely, lonely)), shape=(N, N))).tocsr()
            A.sum_duplicates()
            A.setdiag(np.where(np.isin(np.arange(N), lonely), 1.0, 0.0))
            A.eliminate_zeros()
        A.sort_indices()
        rowsum = np.asarray(A.sum(axis=1)).ravel()
        W = sp.diags(1.0 / rowsum) @ A
        W = sp.csr_matrix(W)
        W.sort_indices()
        sym = (abs(A - A.T) > 1e-12 * max(1.0, float(A.data.max(initial=0.0)))).nnz == 0
        for M in (A, W):
            M.data.setflags(write=False)
        deg = (np.diff(A.indptr) - (A.diagonal() != 0)).astype(np.int64)
        deg.setflags(write=False)
        object.__setattr__(self, "adjacency", A)
        object.__setattr__(self, "weights", W)
        object.__setattr__(self, "degrees", deg)
        object.__setattr__(self, "symmetric", bool(sym))

    # ------------------------------------------------------------------ views
    @property
    def is_complete(self) -> bool:
        return self.kind == "complete"

    @property
    def all_to_all(self) -> bool:
        """``W = (11' - I)/(N-1)``: every agent sees every other with equal weight (the complete
        graph, whatever its kind; the engine and the exact theory then take its O(N) path)."""
        if self.is_complete:
            return True
        N = self.n_agents
        W = self.weights
        if W.nnz != N * (N - 1) or np.any(W.diagonal() != 0.0):
            return False
        return bool(np.allclose(W.data, 1.0 / (N - 1.0), rtol=4e-16 * N, atol=0.0))

    @property
    def n_isolated(self) -> int:
        """Agents that see only themselves (``isolated = "self"``)."""
        if self.is_complete:
            return 0
        return int(np.count_nonzero(self.adjacency.diagonal()))

    @property
    def mean_degree(self) -> float:
        return float(np.mean(self.degrees))

    def weight_matrix(self):
        """``W`` as a CSR matrix, built for the complete graph too (O(N^2) memory there)."""
        if not self.is_complete:
            return self.weights
        N = self.n_agents
        A = sp.csr_matrix(np.ones((N, N)) - np.eye(N))
        return sp.csr_matrix(A / (N - 1.0))

    def dense_weights(self) -> np.ndarray:
        """``W`` as a dense array."""
        return self.weight_matrix().toarray()

    def neighbour_mean(self, x) -> np.ndarray:
        """``xbar^{-k} = sum_j W_kj x^j`` for states ``x`` (N, n) (the complete graph by its
        leave-one-out formula)."""
        x = np.asarray(x, dtype=float)
        if self.is_complete:
            return (x.sum(axis=0) - x) / (self.n_agents - 1.0)
        return self.weights @ x

    def to_dict(self) -> dict:
        """A JSON-ready summary (kind, label, N, seed, degrees, isolated agents)."""
        deg = self.degrees
        return {"kind": self.kind, "label": self.label, "n_agents": self.n_agents, "seed": self.seed,
                "isolated": self.isolated, "n_isolated": self.n_isolated, "symmetric": self.symmetric,
                "mean_degree": float(np.mean(deg)), "min_degree": int(deg.min()), "max_degree": int(deg.max()),
                "edges": (self.n_agents * (self.n_agents - 1) // 2 if self.is_complete
                          else int(self.adjacency.nnz - self.n_isolated) // (2 if self.symmetric else 1))}

    def __repr__(self) -> str:
        d = self.to_dict()
        return (f"Network({self.label!r}, N={self.n_agents}, seed={self.seed}, mean_degree={d['mean_degree']:.4g}, "
                f"degrees {d['min_degree']}..{d['max_degree']}, symmetric={self.symmetric}, "
                f"isolated={self.isolated!r} ({d['n_isolated']}))")

    __str__ = __repr__
    __hash__ = object.__hash__


def _positive_int(name, value, label, minimum=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise ModelError(f"network '{label}': {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class NetworkSpec:
    """A graph family with its parameters and seed (the scenario's ``[network]`` table).

    Parameters
    ----------
    kind : str
        ``complete``, ``ring``, ``random-regular``, ``erdos-renyi``, ``geometric`` or ``file``.
    degree : int, optional
        ``ring``: ``degree/2`` neighbours on each side (even); ``random-regular``: the degree.
    p, mean_degree, log_degree : float, optional
        ``erdos-renyi``: exactly one of the edge probability ``p``, a mean degree
        (``p = mean_degree/(N-1)``) or a mean degree ``log_degree * ln N``.
    radius : float, optional
        ``geometric``: positions uniform in the unit square, an edge within ``radius``.
    file : path, optional
        ``file``: a CSV edge list ``k, j[, weight]`` (0-based agents; header optional);
        the graph's N is the file's.
    directed : bool
        ``file`` only: a row ``k, j`` means k sees j (otherwise both see each other).
    seed : int
        The graph's own seed (random families), apart from the Monte Carlo seed.
    isolated : str
        :data:`ISOLATED`.
    """

    kind: str = "complete"
    degree: int | None = None
    p: float | None = None
    mean_degree: float | None = None
    log_degree: float | None = None
    radius: float | None = None
    file: Path | None = None
    directed: bool = False
    seed: int = 0
    isolated: str = "error"

    def __post_init__(self):
        kinds = KINDS[:-1]
        if self.kind not in kinds:
            raise ModelError(f"network: kind must be one of {', '.join(kinds)}, got {self.kind!r}")
        allowed = {"complete": (), "ring": ("degree",), "random-regular": ("degree",),
                   "erdos-renyi": ("p", "mean_degree", "log_degree"), "geometric": ("radius",),
                   "file": ("file", "directed")}[self.kind]
        for key in ("degree", "p", "mean_degree", "log_degree", "radius", "file"):
            if getattr(self, key) is not None and key not in allowed:
                raise ModelError(f"network '{self.kind}': parameter {key} does not apply (allowed: "
                                 f"{', '.join(allowed) or 'none'})")
        if self.directed and self.kind != "file":
            raise ModelError(f"network '{self.kind}': directed applies to kind = \"file\" only")
        if self.kind in ("ring", "random-regular"):
            d = _positive_int("degree", self.degree, self.kind)
            if self.kind == "ring" and d % 2:
                raise ModelError(f"network 'ring': degree must be even (degree/2 on each side), got {d}")
        if self.kind == "erdos-renyi":
            given = [k for k in ("p", "mean_degree", "log_degree") if getattr(self, k) is not None]
            if len(given) != 1:
                raise ModelError(f"network 'erdos-renyi': give exactly one of p, mean_degree, log_degree, got "
                                 f"{', '.join(given) or 'none'}")
            v = float(getattr(self, given[0]))
            if not (math.isfinite(v) and v > 0.0) or (given[0] == "p" and v > 1.0):
                raise ModelError(f"network 'erdos-renyi': {given[0]} must be positive"
                                 f"{' and at most 1' if given[0] == 'p' else ''}, got {v!r}")
        if self.kind == "geometric":
            r = self.radius
            if r is None or isinstance(r, bool) or not (math.isfinite(float(r)) and float(r) > 0.0):
                raise ModelError(f"network 'geometric': radius must be a positive number, got {r!r}")
        if self.kind == "file" and self.file is None:
            raise ModelError("network 'file': give the edge list's path (file = \"edges.csv\")")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ModelError(f"network: seed must be an integer >= 0, got {self.seed!r}")
        if self.isolated not in ISOLATED:
            raise ModelError(f"network: isolated must be one of {', '.join(ISOLATED)}, got {self.isolated!r}")

    @property
    def label(self) -> str:
        """The family and its parameters (``"erdos-renyi(p=0.2)"``)."""
        params = {"ring": ("degree",), "random-regular": ("degree",),
                  "erdos-renyi": ("p", "mean_degree", "log_degree"), "geometric": ("radius",),
                  "file": ("file",)}.get(self.kind, ())
        inner = ", ".join(f"{k}={getattr(self, k)}" for k in params if getattr(self, k) is not None)
        return f"{self.kind}({inner})" if inner else self.kind

    def edge_probability(self, n_agents: int) -> float:
        """``p`` of an Erdos-Renyi family at ``N`` (capped at 1)."""
        if self.p is not None:
            return float(self.p)
        mean = self.mean_degree if self.mean_degree is not None else self.log_degree * math.log(n_agents)
        return min(1.0, float(mean) / (n_agents - 1.0))

    def expected_edges(self, n_agents: int) -> float:
        """About how many edges the family has at ``N`` (before drawing it; for the memory budget)."""
        N = int(n_agents)
        pairs = N * (N - 1) / 2.0
        if self.kind in ("ring", "random-regular"):
            return min(pairs, N * self.degree / 2.0)
        if self.kind == "erdos-renyi":
            return pairs * self.edge_probability(N)
        if self.kind == "geometric":
            return pairs * min(1.0, math.pi * float(self.radius) ** 2)
        return 0.0     # complete: no matrix; file: bounded by the file's size

    def build(self, n_agents: int) -> Network:
        """The graph at ``N`` agents, drawn from ``Generator(PCG64(SeedSequence([seed, N])))``."""
        N = _positive_int("n_agents", n_agents, self.label, minimum=2)
        check_graph_size(self, N)
        label = self.label
        common = dict(kind=self.kind, n_agents=N, label=label, seed=self.seed, isolated=self.isolated)
        if self.kind == "complete":
            return Network(**common)
        positions = None
        rng = fam.graph_rng(self.seed, N)
        if self.kind == "ring":
            i, j = fam.ring_edges(N, self.degree)
        elif self.kind == "random-regular":
            if self.degree >= N or (N * self.degree) % 2:
                raise ModelError(f"network '{label}' at N={N}: a {self.degree}-regular graph needs degree < N "
                                 f"and N * degree even")
            i, j = fam.random_regular_edges(N, self.degree, rng)
        elif self.kind == "erdos-renyi":
            i, j = fam.erdos_renyi_edges(N, self.edge_probability(N), rng)
        elif self.kind == "geometric":
            i, j, positions = fam.geometric_edges(N, float(self.radius), rng)
        else:
            return read_edge_list(self.file, n_agents=N, directed=self.directed, isolated=self.isolated,
                                  seed=self.seed)
        A = _symmetric_adjacency(N, i, j)
        if positions is not None:
            positions.setflags(write=False)
        return Network(adjacency=A, positions=positions, **common)

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "label": self.label, "seed": self.seed, "isolated": self.isolated}
        for key in ("degree", "p", "mean_degree", "log_degree", "radius"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.file is not None:
            out["file"] = str(self.file)
            out["directed"] = self.directed
        return out


#: Bytes per edge while a family is drawn and stored: the edge arrays, the symmetric COO triple, the
#: CSR adjacency and weights, and their sorting copies (a random-regular pairing keeps Python tuples).
BYTES_PER_EDGE = {"random-regular": 400}
BYTES_PER_EDGE_DEFAULT = 160


def check_graph_size(spec, n_agents: int) -> None:
    """Refuse (:class:`~beamswarm.errors.SizeError`) a family whose edges at ``N`` would not fit in memory,
    before drawing it."""
    from .. import budget

    edges = spec.expected_edges(n_agents)
    per = BYTES_PER_EDGE.get(spec.kind, BYTES_PER_EDGE_DEFAULT)
    budget.check(f"the graph {spec.label} (about {edges:.3g} edges)", {"n_agents": per * edges + 64 * int(n_agents)},
                 {"n_agents": int(n_agents)})


def _symmetric_adjacency(N, i, j, w=None):
    w = np.ones(len(i)) if w is None else np.asarray(w, dtype=float)
    return sp.csr_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(N, N))


#: Largest edge file read (about 20 million edges of ``k,j,weight``); a larger graph is built in Python
#: and given as a matrix (:func:`as_network`).
MAX_EDGE_FILE_BYTES = 1 << 28


def _edge_file_text(path, label) -> str:
    """The text of an edge file: a regular file of at most :data:`MAX_EDGE_FILE_BYTES`, UTF-8 (a BOM is
    dropped)."""
    from .._files import NOT_REGULAR, TOO_LARGE, FileProblem, read_small_file

    try:
        raw = read_small_file(path, MAX_EDGE_FILE_BYTES)
    except FileProblem as exc:
        if exc.kind == NOT_REGULAR:
            raise ModelError(f"network '{label}': {path} is not a regular file ({exc.detail}); give a CSV edge "
                             f"list") from None
        if exc.kind == TOO_LARGE:
            raise ModelError(f"network '{label}': {path} is larger than {MAX_EDGE_FILE_BYTES} bytes (about 20 "
                             f"million edges); build a graph that large in Python and pass its adjacency matrix"
                             ) from None
        raise ModelError(f"network '{label}': cannot read {path}: {exc.detail}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ModelError(f"network '{label}': {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); save the "
                         f"edge list as UTF-8 CSV") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _agent_index(text: str) -> int:
    """An agent index: a non-negative integer, written as an integer (``3``, ``+3``) or an integral
    decimal (``3.0``)."""
    try:
        return int(text)
    except ValueError:
        v = float(text)      # ValueError for text that is not a number
        if not (math.isfinite(v) and v == math.floor(v)):
            raise ValueError(text) from None
        return int(v)


def read_edge_list(path, *, n_agents=None, directed=False, isolated="error", seed=None) -> Network:
    """A :class:`Network` from a CSV edge list ``k, j[, weight]`` (0-based agents).

    The header rule: after comments (``#`` to the end of a line) and blank lines are removed, the
    first line is a header when its first field is not a number (``k,j,weight``,
    ``source,target``); every other line is an edge. So a first line ``0.0,1.0`` or ``+0,1`` is an
    edge, never a header. Agents are non-negative integers, written as integers (``0``, ``+0``)
    or integral decimals (``0.0``); fields are separated by commas and/or spaces; a weight is a
    positive finite number (default 1). The file is UTF-8 (a byte-order mark is dropped), a
    regular file of at most :data:`MAX_EDGE_FILE_BYTES`.

    Undirected unless ``directed`` (then a row means k sees j). ``N`` is the file's (largest
    agent + 1); ``n_agents``, when given, must agree.
    """
    path = Path(path)
    label = f"file({path.name})"
    lines = [line.split("#")[0].strip() for line in _edge_file_text(path, label).splitlines()]
    rows = [(lineno, r) for lineno, r in enumerate(lines, 1) if r]
    if rows and not _is_number(rows[0][1].replace(",", " ").split()[0]):
        rows = rows[1:]   # the header: its first field is not a number
    edges = []
    for lineno, r in rows:
        parts = r.replace(",", " ").split()
        try:
            if len(parts) not in (2, 3):
                raise IndexError
            k, j = _agent_index(parts[0]), _agent_index(parts[1])
            w = float(parts[2]) if len(parts) > 2 else 1.0
        except (ValueError, IndexError):
            raise ModelError(f"network '{label}': line {lineno}: expected 'k, j[, weight]' with integer agents, "
                             f"got {r!r}") from None
        if k < 0 or j < 0 or k == j or not (math.isfinite(w) and w > 0):
            raise ModelError(f"network '{label}': line {lineno}: agents must be distinct and >= 0, weights "
                             f"positive, got {r!r}")
        edges.append((k, j, w))
    if not edges:
        raise ModelError(f"network '{label}': no edges in {path}")
    e = np.array(edges)
    k, j, w = e[:, 0].astype(np.int64), e[:, 1].astype(np.int64), e[:, 2]
    N = int(max(k.max(), j.max())) + 1
    if n_agents is not None and int(n_agents) != N:
        raise ModelError(f"network '{label}': the file has N = {N} agents (largest index + 1), the run asks "
                         f"for {n_agents}")
    key = np.stack([k, j], 1) if directed else np.sort(np.stack([k, j], 1), axis=1)
    if np.unique(key, axis=0).shape[0] != key.shape[0]:
        raise ModelError(f"network '{label}': an edge is listed twice")
    A = (sp.csr_matrix((w, (k, j)), shape=(N, N)) if directed else _symmetric_adjacency(N, k, j, w))
    return Network(kind="file", n_agents=N, adjacency=A, label=label, seed=seed, isolated=isolated)


def as_network(graph, n_agents: int | None = None, *, isolated: str = "error") -> Network:
    """A :class:`Network` from what a caller may hold.

    Accepts a :class:`Network` (its N is checked against ``n_agents``), a :class:`NetworkSpec`
    (built at ``n_agents``), a scipy.sparse matrix or a dense array (the weighted adjacency ``A``,
    row-normalised here), or a networkx graph (converted with its ``weight`` attribute, if
    networkx is importable). ``None`` is the complete graph at ``n_agents``.
    """
    if graph is None:
        if n_agents is None:
            raise ModelError("network: the complete graph needs n_agents")
        return Network(kind="complete", n_agents=n_agents)
    if isinstance(graph, NetworkSpec):
        if n_agents is None:
            raise ModelError(f"network '{graph.label}': a family needs n_agents to draw the graph")
        return graph.build(n_agents)
    if isinstance(graph, Network):
        net = graph
    elif sp.issparse(graph) or isinstance(graph, np.ndarray):
        net = Network(kind="adjacency", n_agents=graph.shape[0], adjacency=sp.csr_matrix(graph, dtype=float),
                      label=f"adjacency(N={graph.shape[0]})", isolated=isolated)
    elif type(graph).__module__.startswith("networkx"):
        import networkx as nx

        nodes = sorted(graph.nodes())
        A = nx.to_scipy_sparse_array(graph, nodelist=nodes, weight="weight", format="csr")
        net = Network(kind="adjacency", n_agents=len(nodes), adjacency=sp.csr_matrix(A, dtype=float),
                      label=f"networkx({type(graph).__name__}, N={len(nodes)})", isolated=isolated)
    else:
        raise ModelError(f"network: expected a Network, NetworkSpec, adjacency matrix or networkx graph, got "
                         f"{type(graph).__name__}")
    if n_agents is not None and int(n_agents) != net.n_agents:
        raise ModelError(f"network '{net.label}' has N = {net.n_agents} agents, the run asks for {n_agents}")
    return net
