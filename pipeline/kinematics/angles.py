"""Angle arithmetic shared by the kinematics: wrapping, and exact ranges over angle intervals.

``arc_box`` bounds an arc ``r (cos t, sin t)``; ``cos_range`` / ``sin_range`` bound cos / sin over
an interval (also used by the optimizer's second-order bounds). All exact, arrays broadcast."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["TWO_PI", "wrap", "arc_box", "cos_range", "sin_range"]

TWO_PI = 2.0 * math.pi


def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


def _contains_angle(lo, hi, c):
    """True where some ``c + 2 pi k`` lies in ``[lo, hi]`` (slightly generous: conservative)."""
    k = np.ceil((lo - c) / TWO_PI - 1e-12)
    return c + TWO_PI * k <= hi + 1e-12


def arc_box(r, lo, hi):
    """Exact axis-aligned bounding box of the arc ``r (cos t, sin t)``, ``t in [lo, hi]``.

    Arrays broadcast; returns ``(bmin (...,2), bmax (...,2))``."""
    r = np.asarray(r, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    c0, s0, c1, s1 = np.cos(lo), np.sin(lo), np.cos(hi), np.sin(hi)
    xmax = np.where(_contains_angle(lo, hi, 0.0), 1.0, np.maximum(c0, c1))
    xmin = np.where(_contains_angle(lo, hi, math.pi), -1.0, np.minimum(c0, c1))
    ymax = np.where(_contains_angle(lo, hi, 0.5 * math.pi), 1.0, np.maximum(s0, s1))
    ymin = np.where(_contains_angle(lo, hi, -0.5 * math.pi), -1.0, np.minimum(s0, s1))
    full = (hi - lo) >= TWO_PI
    xmax = np.where(full, 1.0, xmax)
    ymax = np.where(full, 1.0, ymax)
    xmin = np.where(full, -1.0, xmin)
    ymin = np.where(full, -1.0, ymin)
    bmin = np.stack([xmin, ymin], -1) * r[..., None]
    bmax = np.stack([xmax, ymax], -1) * r[..., None]
    return bmin, bmax


def cos_range(lo, hi):
    """Exact range of cos over [lo, hi] (arrays): extremes at the ends or at multiples of pi inside."""
    c_lo, c_hi = np.cos(lo), np.cos(hi)
    vmin, vmax = np.minimum(c_lo, c_hi), np.maximum(c_lo, c_hi)
    vmax = np.where(np.ceil(lo / (2 * np.pi)) * 2 * np.pi <= hi, 1.0, vmax)
    vmin = np.where(np.ceil((lo - np.pi) / (2 * np.pi)) * 2 * np.pi + np.pi <= hi, -1.0, vmin)
    return vmin, vmax


def sin_range(lo, hi):
    """Exact range of sin over [lo, hi] (arrays)."""
    return cos_range(lo - np.pi / 2, hi - np.pi / 2)

