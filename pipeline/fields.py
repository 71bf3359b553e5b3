"""Scale fields: how a joint's tolerance region depends on where the joint sits on the bed.

A field gives at each bed point p (mm) the per-axis scale s(p) = (sx, sy); the region of a joint at p
is diag(s(p)) R. YAML forms accepted by :func:`make_field` (the value of ``process.field``)::

    None                                         # uniform: s = (1, 1) everywhere
    uniform | {uniform: {}} | {uniform: null}
    {linear: {gradient: [gx, gy], origin: [x0, y0]}}    # isotropic s = 1 + g.(p - origin), g in 1/mm
    {radial: {center: [cx, cy], rate: k}}               # isotropic s = 1 + k |p - center|, k in 1/mm
    {grid: {x: [...], y: [...], sx: [[...]], sy: [[...]]}}

Grid indexing: ``sx[i][j]`` and ``sy[i][j]`` are the scales at the node ``(x[j], y[i])``, i.e. the
tables have ``len(y)`` rows of ``len(x)`` values (row i is the line y = y[i]). Between nodes the
scale is bilinear; outside the grid it is that of the nearest point of the grid rectangle (clamped).
``x`` and ``y`` need at least 2 strictly increasing values; node scales must be finite and > 0.

All keys are required (nothing is silently defaulted). Errors are RegionError with the sub-path
first (``"grid.sx: shape (2, 3) does not match y (3) by x (3)"``).

Whether the scale stays positive over the bed is the spec's check: use :meth:`Field.min_scale`.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .errors import RegionError
from .regions import _number, _suggest  # one validation vocabulary for regions and fields

__all__ = [
    "Field",
    "UniformField",
    "LinearField",
    "RadialField",
    "GridField",
    "FIELD_KINDS",
    "make_field",
]

FIELD_KINDS = ("uniform", "linear", "radial", "grid")


class Field:
    """Per-axis scale field over the bed (immutable). Positions in mm, scales dimensionless."""

    kind: str = ""
    uniform: bool = False

    def scale(self, p: np.ndarray) -> np.ndarray:
        """Scale (sx, sy) at bed points p (...,2) -> (...,2)."""
        raise NotImplementedError

    def scale_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact min and max of each axis scale over the boxes [lo, hi] (K,2) -> (smin, smax) (K,2)."""
        raise NotImplementedError

    def min_scale(self, bed: Sequence[float]) -> float:
        """Exact minimum of both axis scales over the bed rectangle [0, X] x [0, Y] (bed = (X, Y) mm)."""
        X, Y = float(bed[0]), float(bed[1])
        smin, _ = self.scale_range(np.array([[0.0, 0.0]]), np.array([[X, Y]]))
        return float(smin.min())

    def max_scale(self, bed: Sequence[float]) -> float:
        """Exact maximum of both axis scales over the bed rectangle [0, X] x [0, Y]."""
        X, Y = float(bed[0]), float(bed[1])
        _, smax = self.scale_range(np.array([[0.0, 0.0]]), np.array([[X, Y]]))
        return float(smax.max())

    def lipschitz(self) -> float:
        """Bound on |grad s| (1/mm), max over both axes: |s(p) - s(q)| <= L |p - q| per axis."""
        raise NotImplementedError

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is immutable")

    def _set(self, **kw: Any) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)


def _boxes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(lo, dtype=float).reshape(-1, 2)
    hi = np.asarray(hi, dtype=float).reshape(-1, 2)
    return np.minimum(lo, hi), np.maximum(lo, hi)


class UniformField(Field):
    """s = (1, 1) everywhere."""

    kind = "uniform"
    uniform = True

    def scale(self, p):
        p = np.asarray(p, dtype=float)
        return np.ones(p.shape[:-1] + (2,))

    def scale_range(self, lo, hi):
        lo, _ = _boxes(lo, hi)
        return np.ones_like(lo), np.ones_like(lo)

    def lipschitz(self) -> float:
        return 0.0

    def __repr__(self) -> str:
        return "UniformField()"


class LinearField(Field):
    """Isotropic s = 1 + g.(p - origin), g (1/mm) the gradient, origin (mm)."""

    kind = "linear"

    def __init__(self, gradient: Sequence[float], origin: Sequence[float]):
        g = np.array(gradient, dtype=float)
        o = np.array(origin, dtype=float)
        g.setflags(write=False)
        o.setflags(write=False)
        self._set(gradient=g, origin=o, uniform=bool(np.all(g == 0)))

    def scale(self, p):
        p = np.asarray(p, dtype=float)
        s = 1.0 + (p - self.origin) @ self.gradient
        return np.stack([s, s], axis=-1)

    def scale_range(self, lo, hi):
        lo, hi = _boxes(lo, hi)
        g = self.gradient
        # linear: extremes at the corners; per axis pick the end that minimises / maximises g_k x_k
        pmin = np.where(g >= 0, lo, hi)
        pmax = np.where(g >= 0, hi, lo)
        smin = 1.0 + (pmin - self.origin) @ g
        smax = 1.0 + (pmax - self.origin) @ g
        return np.stack([smin, smin], -1), np.stack([smax, smax], -1)

    def lipschitz(self) -> float:
        return float(np.hypot(*self.gradient))

    def __repr__(self) -> str:
        return f"LinearField(gradient={self.gradient.tolist()}, origin={self.origin.tolist()})"


class RadialField(Field):
    """Isotropic s = 1 + rate |p - center|, rate (1/mm, any sign), center (mm)."""

    kind = "radial"

    def __init__(self, center: Sequence[float], rate: float):
        c = np.array(center, dtype=float)
        c.setflags(write=False)
        self._set(center=c, rate=float(rate), uniform=(float(rate) == 0.0))

    def scale(self, p):
        p = np.asarray(p, dtype=float)
        r = np.hypot(p[..., 0] - self.center[0], p[..., 1] - self.center[1])
        s = 1.0 + self.rate * r
        return np.stack([s, s], axis=-1)

    def scale_range(self, lo, hi):
        lo, hi = _boxes(lo, hi)
        c = self.center
        near = np.clip(c, lo, hi)
        rmin = np.hypot(*(near - c).T)
        far = np.where(np.abs(lo - c) >= np.abs(hi - c), lo, hi)
        rmax = np.hypot(*(far - c).T)
        a, b = 1.0 + self.rate * rmin, 1.0 + self.rate * rmax
        smin, smax = np.minimum(a, b), np.maximum(a, b)
        return np.stack([smin, smin], -1), np.stack([smax, smax], -1)

    def lipschitz(self) -> float:
        return abs(self.rate)

    def __repr__(self) -> str:
        return f"RadialField(center={self.center.tolist()}, rate={self.rate})"


class GridField(Field):
    """Measured per-axis scales on a rectilinear grid, bilinear inside, clamped outside.

    ``sx[i, j]``, ``sy[i, j]`` are the scales at node ``(x[j], y[i])``; arrays (len(y), len(x)).
    """

    kind = "grid"

    def __init__(self, x: Sequence[float], y: Sequence[float], sx: Any, sy: Any):
        arrs = {k: np.array(v, dtype=float) for k, v in (("x", x), ("y", y), ("sx", sx), ("sy", sy))}
        for a in arrs.values():
            a.setflags(write=False)
        vals = np.stack([arrs["sx"], arrs["sy"]], axis=-1)  # (ny, nx, 2)
        vals.setflags(write=False)
        uniform = bool(np.all(vals == 1.0))
        self._set(x=arrs["x"], y=arrs["y"], sx=arrs["sx"], sy=arrs["sy"], _v=vals, uniform=uniform)

    def _locate(self, t: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(t, nodes[0], nodes[-1])
        k = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, len(nodes) - 2)
        w = (t - nodes[k]) / (nodes[k + 1] - nodes[k])
        return k, w

    def scale(self, p):
        p = np.asarray(p, dtype=float)
        j, wx = self._locate(p[..., 0], self.x)
        i, wy = self._locate(p[..., 1], self.y)
        v = self._v
        wx, wy = wx[..., None], wy[..., None]
        return ((1 - wy) * ((1 - wx) * v[i, j] + wx * v[i, j + 1])
                + wy * ((1 - wx) * v[i + 1, j] + wx * v[i + 1, j + 1]))

    def scale_range(self, lo, hi, *, chunk: int = 2_000_000):
        """Exact: on each grid cell the scale is bilinear, so over the box its extremes lie at the
        points of {box x-ends and grid x inside} x {box y-ends and grid y inside} (box corners, box
        edges crossing grid lines, grid nodes inside). Boxes are clamped to the grid first."""
        lo, hi = _boxes(lo, hi)
        x, y = self.x, self.y
        lo = np.stack([np.clip(lo[:, 0], x[0], x[-1]), np.clip(lo[:, 1], y[0], y[-1])], -1)
        hi = np.stack([np.clip(hi[:, 0], x[0], x[-1]), np.clip(hi[:, 1], y[0], y[-1])], -1)
        K = len(lo)
        smin = np.empty((K, 2))
        smax = np.empty((K, 2))
        per = (len(x) + 2) * (len(y) + 2)
        step = max(1, chunk // per)
        for s0 in range(0, K, step):
            l, h = lo[s0:s0 + step], hi[s0:s0 + step]
            xc = np.concatenate([l[:, :1], h[:, :1], np.broadcast_to(x, (len(l), len(x)))], 1)
            xc = np.where((xc >= l[:, :1]) & (xc <= h[:, :1]), xc, l[:, :1])
            yc = np.concatenate([l[:, 1:], h[:, 1:], np.broadcast_to(y, (len(l), len(y)))], 1)
            yc = np.where((yc >= l[:, 1:]) & (yc <= h[:, 1:]), yc, l[:, 1:])
            P = np.stack(np.broadcast_arrays(xc[:, :, None], yc[:, None, :]), -1)  # (k, nx+2, ny+2, 2)
            S = self.scale(P).reshape(len(l), -1, 2)
            smin[s0:s0 + step] = S.min(1)
            smax[s0:s0 + step] = S.max(1)
        return smin, smax

    def lipschitz(self) -> float:
        v = self._v
        dx = np.diff(self.x)[None, :, None]
        dy = np.diff(self.y)[:, None, None]
        gx = np.abs(np.diff(v, axis=1)) / dx  # (ny, nx-1, 2): d/dx along each grid row
        gy = np.abs(np.diff(v, axis=0)) / dy  # (ny-1, nx, 2)
        # in cell (i, j) |ds/dx| <= max of rows i, i+1; |ds/dy| <= max of columns j, j+1
        cx = np.maximum(gx[:-1], gx[1:])      # (ny-1, nx-1, 2)
        cy = np.maximum(gy[:, :-1], gy[:, 1:])
        return float(np.max(np.hypot(cx, cy)))

    def __repr__(self) -> str:
        return f"GridField(x={self.x.tolist()}, y={self.y.tolist()}, ...)"


# ----------------------------------------------------------------------------------------------
# make_field
# ----------------------------------------------------------------------------------------------

def _vec2(x: Any, path: str) -> np.ndarray:
    if isinstance(x, (str, bytes)) or not isinstance(x, Sequence) or len(x) != 2:
        raise RegionError(f"{path}: expected [x, y], got {x!r}", x)
    return np.array([_number(x[0], f"{path}[0]"), _number(x[1], f"{path}[1]")])


def _mapping(obj: Any, path: str, required: Sequence[str]) -> dict:
    if not isinstance(obj, Mapping):
        raise RegionError(f"{path}: expected a mapping with keys {', '.join(required)}, got {obj!r}", obj)
    for k in obj:
        if k not in required:
            raise RegionError(f"{path}: unknown key '{k}' (valid: {', '.join(required)}){_suggest(k, required)}", obj)
    for k in required:
        if k not in obj:
            raise RegionError(f"{path}.{k}: missing (required: {', '.join(required)})", obj)
    return dict(obj)


def _axis(vals: Any, path: str) -> np.ndarray:
    if isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence):
        raise RegionError(f"{path}: expected a list of numbers, got {vals!r}", vals)
    if len(vals) < 2:
        raise RegionError(f"{path}: needs at least 2 values, got {len(vals)}", vals)
    a = np.array([_number(v, f"{path}[{k}]") for k, v in enumerate(vals)])
    bad = np.nonzero(np.diff(a) <= 0)[0]
    if len(bad):
        k = int(bad[0]) + 1
        raise RegionError(f"{path}: must be strictly increasing ({path}[{k}] = {a[k]:g} after {a[k - 1]:g})", vals)
    return a


def _table(vals: Any, path: str, ny: int, nx: int) -> np.ndarray:
    if isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence) or any(
            isinstance(r, (str, bytes)) or not isinstance(r, Sequence) for r in vals):
        raise RegionError(f"{path}: expected a list of rows (lists of numbers), got {vals!r}", vals)
    lens = {len(r) for r in vals}
    if len(lens) > 1:
        raise RegionError(f"{path}: rows have different lengths {sorted(lens)}", vals)
    shape = (len(vals), lens.pop() if lens else 0)
    if shape != (ny, nx):
        raise RegionError(f"{path}: shape {shape} does not match y ({ny}) by x ({nx})", vals)
    t = np.empty(shape)
    for i, r in enumerate(vals):
        for j, v in enumerate(r):
            t[i, j] = _number(v, f"{path}[{i}][{j}]")
            if not t[i, j] > 0:
                raise RegionError(f"{path}[{i}][{j}]: must be > 0, got {v!r}", vals)
    return t


def make_field(obj: Any = None) -> Field:
    """Build a field from its YAML value (see module doc); None gives the uniform field.

    Raises RegionError whose message starts with the sub-path ("grid.x: must be strictly increasing ...").
    """
    if obj is None or obj == "uniform":
        return UniformField()
    if isinstance(obj, Field):
        return obj
    if not isinstance(obj, Mapping) or len(obj) != 1:
        raise RegionError(
            f"expected a mapping with exactly one field kind ({', '.join(FIELD_KINDS)}), got {obj!r}", obj)
    (kind, val), = obj.items()
    if kind not in FIELD_KINDS:
        raise RegionError(
            f"unknown field kind '{kind}' (valid: {', '.join(FIELD_KINDS)}){_suggest(kind, FIELD_KINDS)}", obj)
    if kind == "uniform":
        if val not in (None, {}):
            raise RegionError(f"uniform: takes no parameters, got {val!r}", obj)
        return UniformField()
    if kind == "linear":
        m = _mapping(val, "linear", ("gradient", "origin"))
        return LinearField(_vec2(m["gradient"], "linear.gradient"), _vec2(m["origin"], "linear.origin"))
    if kind == "radial":
        m = _mapping(val, "radial", ("center", "rate"))
        return RadialField(_vec2(m["center"], "radial.center"), _number(m["rate"], "radial.rate"))
    m = _mapping(val, "grid", ("x", "y", "sx", "sy"))
    x = _axis(m["x"], "grid.x")
    y = _axis(m["y"], "grid.y")
    sx = _table(m["sx"], "grid.sx", len(y), len(x))
    sy = _table(m["sy"], "grid.sy", len(y), len(x))
    return GridField(x, y, sx, sy)
