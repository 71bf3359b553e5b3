"""The branch-and-bound search (:func:`optimize`) and its result (:class:`Result`)."""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from ..errors import InfeasibleError, KinematicsError
from .bounds import DEFAULT_TIME_LIMIT, TWO_PI, ScaleError, region_symmetries, same_region
from .pose import SPEC_FIELD, pose_json
from .output_accuracy import P997_STOP, p997_search, problem_for
from .floors import floor_problems, largest_link
from .placement import into_offset_box
from .problem import Problem

__all__ = ["Result", "optimize", "search_symmetries", "circuit_domains", "parametrization", "split_boxes"]

ROUND_SECONDS = 2.0
"""A search round (one batch of boxes split and bounded) longer than this halves the batch, so that a time
limit is met within about a round. Set well above a normal round (up to 2,048 boxes, 0.1-0.4 s here). Only a
search with a time limit (or deadline) adapts its batch: without one, the boxes it visits, and its figures at
a box limit, are a function of its inputs alone, not of the machine's load (a loaded CI machine once took
longer than this per round and changed a search's boxes)."""


@dataclass
class Result:
    """The certified optimum and everything the report needs."""

    mech: object
    problem: Problem
    q: np.ndarray
    branches: tuple
    value: float
    lower_bound: float
    gap: float
    certified: bool
    positions: dict
    boxes: int
    seconds: float
    optima: list = dc_field(default_factory=list)  # single link: every optimal orientation (deg)
    stop: str = "gap reached"  # why the search ended: "gap reached", or the limit that stopped it
    floors: list = dc_field(default_factory=list)  # the link floors searched (.floors): link, bound, boxes, stop

    def to_json(self) -> dict:
        return pose_json(self)


def optimize(mech, gap: float = 1e-6, *, linkage=None, margin: float | None = None, same_layer=(),
             max_boxes: int = 50_000_000, batch: int = 512, time_limit: float | None = DEFAULT_TIME_LIMIT,
             deadline: float | None = None, progress=None, symmetries: bool = True,
             workers: int | None = None, clearance=None) -> Result:
    """Certified global minimum of the objective over all feasible build poses of ``mech``.

    ``gap``: the relative optimality gap to certify. ``margin`` raises the bed margin (the build passes
    the outline's half width so every outline fits). ``same_layer``: [(link_a, link_b, r_a, r_b,
    clearance)] pairs of links printed in one layer, which must keep ``clearance`` between their outlines
    (hulls of discs of radius r at their joints), as data from the caller (the fabrication decides them:
    :func:`pipeline.layers.same_layer_pairs`); none by default. ``progress(best, lower_bound, boxes)`` is called
    after every round (for progress bars). ``clearance``: the joints' radial clearances {joint: mm}, which
    the accuracy objectives need (data from the caller, like ``same_layer``:
    :func:`pipeline.accuracy.joint_clearances`). Raises InfeasibleError when no pose is feasible (``proved``
    True when the search showed every box infeasible, False when a limit stopped it first) and ScaleError
    when double precision cannot carry the requested gap at the spec's magnitudes. ``symmetries``: use the
    exact symmetries of :func:`search_symmetries` to search less (False: search everything). ``workers``:
    processes that evaluate the boxes of a large round in parallel (default: the machine's cores, at most 4;
    1: none). Boxes are independent, so the result does not depend on it; workers are forked (numpy only,
    no OCCT) and get only the boxes' corners.

    Time: ``time_limit`` (seconds, None for none) counts from this call; ``deadline`` (a
    ``time.monotonic()`` instant) lets a command apply one limit to all its work, set-up included. The
    search stops at the earlier of the two and the result then says ``certified`` False, the gap reached
    and ``stop`` (why).

    Certificate: the search stops when ``UB - LB <= gap * UB`` with no absolute slack. Every lower bound
    subtracts the distances' certified error and a rounding budget (``ROUND_FACTOR``), so LB is a proved
    bound in floating point; weights are normalised by a power of two, so their magnitude is immaterial.
    """
    from ..kinematics import Linkage

    t0 = time.perf_counter()
    stop_at = math.inf if time_limit is None else time.monotonic() + float(time_limit)
    if deadline is not None:
        stop_at = min(stop_at, float(deadline))
    try:
        lk = linkage or parametrization(mech, Linkage)
    except KinematicsError as err:  # name the file, like every other bad-input message
        raise KinematicsError(f"{getattr(mech, 'source', mech.name)}: links: {err}", err.links) from err
    P = problem_for(mech, lk, clearance, margin=margin, same_layer=same_layer, gap=gap)
    all_optima = P.m == 0 and P.uniform
    sym = search_symmetries(P) if symmetries else []
    P.symmetries = sym
    LO, HI, BR = _initial_boxes(P, sym)
    floors = floor_problems(P)
    keep_heap()
    pool = _Pool([P, *floors.values()], workers)
    try:
        return _search(P, mech, LO, HI, BR, pool, gap=gap, all_optima=all_optima, max_boxes=max_boxes,
                       batch=batch, time_limit=time_limit, deadline=deadline, stop_at=stop_at, t0=t0,
                       progress=progress, floors=floors)
    finally:
        pool.close()


def _initial_boxes(P: Problem, sym):
    """The search's first boxes (LO, HI, branch set indices): per branch set, a grid over the input
    domain that keeps the working range on its circuit (:func:`circuit_domains`), less what the
    symmetries ``sym`` make redundant. Raises InfeasibleError when no circuit reaches the working range."""
    D = P.D
    splits = [16] + [16] * P.m + [4] * (P.D - 1 - P.m)
    cells = np.array(list(itertools.product(*[range(s) for s in splits])))
    domains = circuit_domains(P)
    for bi, dom in enumerate(domains):
        if dom is None:
            continue
        if "half-turn" in sym:
            dom[1][0] = math.pi
        if "mirror" in sym and P.branch_sets[bi] and P.branch_sets[bi][0] < 0:
            domains[bi] = None
    LOs, HIs, BRs = [], [], []
    for bi, dom in enumerate(domains):
        if dom is None:
            continue
        dlo, dhi = dom
        axes = [np.linspace(dlo[k], dhi[k], splits[k] + 1) for k in range(D)]
        LOs.append(np.stack([axes[k][cells[:, k]] for k in range(D)], -1))
        HIs.append(np.stack([axes[k][cells[:, k] + 1] for k in range(D)], -1))
        BRs.append(np.full(len(cells), bi))
    if not LOs:
        mech = P.mech
        raise InfeasibleError(f"{mech.source}: motion: the working range {P.motion_range_deg} deg of "
                              f"{P.motion_link} is not reachable on any circuit of the mechanism", obj=mech)
    return np.concatenate(LOs), np.concatenate(HIs), np.concatenate(BRs)


HEAP = ((-1, 512 << 20), (-2, 64 << 20), (-3, 64 << 20))
"""glibc ``mallopt`` settings for the search (M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, bytes): keep
freed memory in the heap and serve arrays up to 64 MB from it. A bound evaluation allocates and frees
thousands of temporaries of 0.1-2 MB; by default each of these is a fresh ``mmap`` and every page of it
faults on first touch, and two processes faulting at once (the workers) ran about 1.5x slower each
here than one alone: with these settings they run at one's speed (a round of 1,024 field four-bar
boxes: 265 ms per worker before, 169 after), and one process about 5 % faster."""
_HEAP_SET = False


def keep_heap() -> bool:
    """Apply :data:`HEAP` to this process once (its forked workers inherit it); False where the C library
    is not glibc (nothing changed). Speed only: the settings change where memory comes from, not what
    is computed; a process keeps at most 512 MB of freed heap."""
    global _HEAP_SET
    if _HEAP_SET:
        return True
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        _HEAP_SET = all(libc.mallopt(k, v) == 1 for k, v in HEAP)
    except (OSError, AttributeError):
        return False
    return _HEAP_SET


class _Pool:
    """Forked worker processes evaluating chunks of boxes (``_eval``) for a search's Problems (its own and
    its link floors', :mod:`.floors`); a no-op with one worker or where fork is unavailable. Rounds under ``min_boxes`` boxes stay in this process (a round's
    fixed cost, paid by each worker on its share, outweighs the gain below that: :data:`ROUND_PARTS`)."""

    min_boxes = 256

    def __init__(self, problems, workers: int | None):
        import os

        self.n = min(4, os.cpu_count() or 1) if workers is None else int(workers)
        self.pool = None
        self.problems = list(problems)

    def _start(self):
        """Fork the workers (lazily: small searches never pay for them). They inherit the Problems."""
        import multiprocessing as mp

        import threading

        global _WORKER_PROBLEMS
        # fork only from a single-threaded, non-daemonic process: a daemonic worker (a Dask worker,
        # a multiprocessing pool's) may not have children, and forking a threaded process can deadlock
        if ("fork" not in mp.get_all_start_methods() or mp.current_process().daemon
                or threading.active_count() > 1):
            self.n = 1
            return
        _WORKER_PROBLEMS = self.problems
        try:
            self.pool = mp.get_context("fork").Pool(self.n)
        finally:
            _WORKER_PROBLEMS = None

    def eval(self, P: Problem, LO, HI, BR, cut=math.inf):
        k = next((i for i, Q in enumerate(self.problems) if Q is P), None)
        if self.n <= 1 or len(LO) < self.min_boxes or k is None:
            return _eval(P, LO, HI, BR, cut)
        if self.pool is None:
            self._start()
            if self.pool is None:
                return _eval(P, LO, HI, BR, cut)
        parts = np.array_split(np.arange(len(LO)), self.n)
        res = self.pool.map(_eval_worker, [(k, LO[r], HI[r], BR[r], cut) for r in parts])
        return tuple(np.concatenate([r[i] for r in res]) for i in range(3))

    def close(self):
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None


_WORKER_PROBLEMS = None  # the Problems a forked worker inherits (set only while the pool forks)


def _eval_worker(args):
    k, *rest = args
    return _eval(_WORKER_PROBLEMS[k], *rest)


def _search(P, mech, LO, HI, BR, pool, *, gap, all_optima, max_boxes, batch, time_limit, deadline, stop_at,
            t0, progress, floors=None, abandon_below=-math.inf, enough=math.inf):
    """The branch-and-bound loop of :func:`optimize` (see there). ``floors``: {link: Problem} of the link
    floors (:mod:`.floors`), run from round :data:`FLOOR_ROUNDS`. A floor's own search stops as soon as its
    incumbent is below ``abandon_below`` (its bound can then no longer be of use) or its lower bound reaches
    ``enough`` (what its use needs)."""
    # the initial grid in chunks, within the time limit (boxes not reached keep the bound -inf)
    LB = np.full(len(LO), -np.inf)
    UBX = np.full(len(LO), np.inf)
    SC = np.zeros(LO.shape)  # per box and axis, what its width costs the bound (Problem.evaluate_boxes)
    for s0 in range(0, len(LO), 1024):
        if s0 and time.monotonic() > stop_at:  # the first chunk always: a pose to report, however short
            break
        k = slice(s0, s0 + 1024)
        LB[k], UBX[k], SC[k] = pool.eval(P, LO[k], HI[k], BR[k])
    keep = LB < np.inf
    LO, HI, BR, LB, UBX, SC = LO[keep], HI[keep], BR[keep], LB[keep], UBX[keep], SC[keep]
    ub = np.inf
    best = None
    nbox = len(keep)

    def update(lo, hi, br, ubx):
        nonlocal ub, best
        if len(ubx) and np.min(ubx) < ub:
            k = int(np.argmin(ubx))
            ub = float(ubx[k])
            best = (0.5 * (lo[k] + hi[k]), int(br[k]))

    update(LO, HI, BR, UBX)
    certified = False
    stop = ""
    pruned_lb = np.inf  # smallest lower bound among boxes pruned by the incumbent
    scale_checked = P.uniform
    last_round = 0.0
    rounds = next_local = 0
    every = LOCAL_EVERY
    calib = np.ones(P.D)  # the split scores' per-axis multipliers (_calibrate)
    floor = -math.inf  # a proved lower bound of every box (the link floors, .floors)
    tried: list = []  # the link floors searched: {link, lower_bound (mm), boxes, stop}

    def lower():  # the search's lower bound: its boxes', the pruned boxes', the floor's (all below ub)
        return max(min(float(np.min(LB)) if len(LB) else np.inf, pruned_lb, ub), min(floor, ub))
    while True:
        cut = math.inf  # the pruning level (none before an incumbent)
        if np.isfinite(ub):
            if not scale_checked:
                P.check_scale(ub)  # the optimum is at most ub: refuse when rounding would eat the gap
                scale_checked = True
            # prune at half the gap so that a later, better incumbent still certifies the pruned boxes
            eps = 0.5 * gap * abs(ub)
            cut = ub if all_optima else ub - eps
            keep = LB <= cut
            if not keep.all():
                pruned_lb = min(pruned_lb, float(np.min(LB[~keep])))
            LO, HI, BR, LB, UBX, SC = LO[keep], HI[keep], BR[keep], LB[keep], UBX[keep], SC[keep]
        glb = lower()
        if (floors and len(tried) < len(floors) and rounds >= FLOOR_ROUNDS and best is not None
                and ub - glb > gap * abs(ub)):
            name = largest_link(P, best[0], P.branch_sets[best[1]])
            if all(t["link"] != name for t in tried):
                f, used, why = _floor(floors[name], pool, glb, ub, gap, max(0, max_boxes - nbox), deadline, stop_at)
                tried.append({"link": name, "lower_bound": f if math.isfinite(f) else None, "boxes": used,
                              "stop": why})
                nbox += used
                if f > floor:
                    floor = f
                    LB = np.maximum(LB, floor)
                    glb = lower()
        if progress is not None:
            progress(ub * P.wscale, glb * P.wscale, nbox)
        if np.isfinite(ub) and ub - glb <= gap * abs(ub):
            if not all_optima or np.all(UBX - LB <= gap * abs(ub)):
                certified = True
                stop = "gap reached"
                break
        if not len(LB):
            stop = "every box pruned"
            break
        if ub < abandon_below or glb >= enough:
            stop = "incumbent below the floor's use" if ub < abandon_below else "bound reached its use"
            break
        if nbox >= max_boxes:
            stop = f"box limit ({max_boxes} boxes) reached"
            break
        # stop when the next round would likely end past the limit (a round's cost is about the last one's)
        if time.monotonic() + last_round > stop_at:
            stop = "time limit reached" + (f" ({time_limit:g} s)" if time_limit is not None and deadline is None else "")
            break
        # choose boxes to split
        round_t0 = time.monotonic()
        if all_optima and np.isfinite(ub) and ub - glb <= gap * abs(ub):
            cand = np.flatnonzero(UBX - LB > gap * abs(ub))
            sel = cand[:batch]
        else:
            nsel = min(batch, len(LB))
            sel = np.argpartition(LB, nsel - 1)[:nsel] if nsel < len(LB) else np.arange(len(LB))
        n = len(sel)
        if rounds % PROBE_EVERY == 0 and np.isfinite(cut) and not P.uniform and P.D > 1:
            pick = sel[np.unique(np.linspace(0, n - 1, min(n, PROBE_BOXES)).astype(int))]
            calib, used = _calibrate(P, pool, LO[pick], HI[pick], BR[pick], LB[pick], SC[pick], cut, calib)
            nbox += used
        lo2, hi2, parent = split_boxes(LO[sel], HI[sel], SC[sel] * calib, _levels(n, batch))
        br2 = BR[sel][parent]
        # boxes whose bound exceeds the cut are pruned below: no dearer bound for those (speed only)
        lb2, ubx2, sc2 = pool.eval(P, lo2, hi2, br2, cut)
        # a part's own bound can come out below its parent's (other centre, other witnesses); the
        # parent's holds on it too, so each part keeps the larger: the search's lower bound never falls
        lb2 = np.maximum(lb2, LB[sel][parent])
        nbox += len(lo2)
        mask = np.ones(len(LB), bool)
        mask[sel] = False
        ok = np.isfinite(lb2)
        LO = np.concatenate([LO[mask], lo2[ok]])
        HI = np.concatenate([HI[mask], hi2[ok]])
        BR = np.concatenate([BR[mask], br2[ok]])
        LB = np.concatenate([LB[mask], lb2[ok]])
        UBX = np.concatenate([UBX[mask], ubx2[ok]])
        SC = np.concatenate([SC[mask], sc2[ok]])
        update(lo2[ok], hi2[ok], br2[ok], ubx2[ok])
        if rounds >= next_local and len(LB) and ub - float(np.min(LB)) > gap * abs(ub):
            got = _local(P, LO, HI, BR, LB, ub, np.random.default_rng(rounds))
            # after a local solve that found nothing better by a tenth of the gap, wait twice as long
            found = got is not None and got[0] < ub - 0.1 * gap * abs(ub)
            every = LOCAL_EVERY if found else min(2 * every, LOCAL_MAX_EVERY)
            next_local = rounds + every
            if got is not None:
                ub, best = got
        rounds += 1
        last_round = time.monotonic() - round_t0
        # keep rounds short so that a limit is met closely (only where there is one: see ROUND_SECONDS)
        if math.isfinite(stop_at) and last_round > ROUND_SECONDS and batch > 32:
            batch //= 2
    if best is None:
        src = getattr(mech, "source", mech.name)
        if not len(LB):
            err = InfeasibleError(f"{src}: {_infeasibility_message(P, nbox)}", obj=mech)
            err.proved = True
        else:
            err = InfeasibleError(f"{src}: {_infeasibility_message(P, nbox, proved=False, stop=stop)}", obj=mech)
            err.proved = False
        raise err
    glb = lower()
    q, bi = best
    if ub - glb > 0.01 * gap * abs(ub):  # worth a few evaluations only when the bound is not already tight
        # certified: the short coordinate search (nearly every search ends here); open: the long one
        long = not certified
        q, ub = _polish(P, q, P.branch_sets[bi], ub, (P.dhi - P.dlo) * 1e-4, iters=40 if long else 16,
                        ndir=8 if long else 0)
    res_gap = (ub - glb) / abs(ub) if ub > 0 else (0.0 if glb >= ub else math.inf)
    certified = certified or res_gap <= gap  # the polish may close the gap
    if certified:
        stop = "gap reached"
    if P.kind == "accuracy_p997":  # statistical: local search from the certified worst-case optimum
        order = np.argsort(UBX)[:3]
        starts = [(q, bi)] + [(0.5 * (LO[k] + HI[k]), int(BR[k])) for k in order if np.isfinite(UBX[k])]
        q, bi, ub = p997_search(P, starts, (P.dhi - P.dlo) * 1e-2)
        glb, res_gap, certified, stop = 0.0, 1.0, False, P997_STOP
    pos = _final_positions(P, q, P.branch_sets[bi])
    res = Result(mech, P, q, P.branch_sets[bi], ub * P.wscale, glb * P.wscale, res_gap, certified, pos, nbox,
                 time.perf_counter() - t0, stop=stop, floors=tried)
    if all_optima:
        res.optima = _clusters(LO, HI, UBX, ub, gap, P.wscale)
    return res


def search_symmetries(P: Problem) -> list:
    """Exact symmetries of the objective and of the feasible set that let the search cover less.

    * "half-turn": uniform field, each M = R_j (+) (-R_i) centrally symmetric (M = -M): every region
      centrally symmetric, or, for the links' variabilities (no rail, not the output point's accuracy,
      which use the regions themselves), each pair's two regions centrally symmetric or the same region
      (then M = R (+) (-R) = -M, whatever R). D_min and D_max at -d then equal those at d; turning the
      whole mechanism by pi changes no variability and no constraint (angles, spacings and the bed extent
      are invariant): psi in [0, pi] suffices.
    * "mirror": uniform field, every region symmetric about the machine's x axis, every link binary (its
      mirror image is the same link), the branch free and no working range: the mirror image of a pose
      about the x axis is a pose (all dyad signs flipped) with the same variabilities and constraint
      values, so the branch sets whose first dyad sign is -1 need no search (a full-turn working range is
      its own mirror image; a partial one is not, and keeps every branch). Not for the output point's
      accuracy (its point need not lie on its link's axis).
    Single links keep the whole circle (every optimal orientation is listed)."""
    if not P.uniform or P.m == 0:
        return []
    cs, ms = zip(*(region_symmetries(P.mech.regions[j]) for j in P.joints))
    central = dict(zip(P.joints, cs))
    R = P.mech.regions
    pairs = (not P.line_terms and not P.kind.startswith("accuracy")
             and all((central[p.i] and central[p.j]) or same_region(R[p.i], R[p.j]) for p in P.pairs))
    out = []
    if all(cs) or pairs:
        out.append("half-turn")
    binary = all(len(P.mech.links[n].joints) == 2 for n in P.links)
    if (all(ms) and binary and P.lk.dyads and getattr(P.mech, "branch", None) is None
            and not P.kind.startswith("accuracy")
            and (P.motion_range_deg is None or P.motion_range_deg[1] - P.motion_range_deg[0] >= 360.0)):
        out.append("mirror")
    return out


def circuit_domains(P: Problem, n: int = 1440):
    """Per branch set, the pose-variable box whose input interval is the circuit that carries the spec's
    working range (``motion.range_deg``), or None when that branch set cannot reach it (kinematic branch
    safety: a closed chain built on another circuit cannot reach its working poses without
    disassembly). Without a range, or with several inputs, every branch set keeps the whole domain."""
    full = [(P.dlo.copy(), P.dhi.copy()) for _ in P.branch_sets]
    rng = P.motion_range_deg
    if rng is None:
        return full
    r0, r1 = np.radians(rng[0]), np.radians(rng[1])
    th = np.arange(n) * (TWO_PI / n)
    out = []
    for bi, br in enumerate(P.branch_sets):
        ok = np.asarray(P.lk.solve(th[:, None], np.asarray(br, int)).ok, bool)
        if ok.all():
            out.append(full[bi])
            continue
        if r1 - r0 >= TWO_PI - 1e-9 or not ok.any():
            out.append(None)
            continue
        # closing runs, rotated so that index 0 is a non-closing sample
        s0 = int(np.flatnonzero(~ok)[0])
        okr = np.roll(ok, -s0)
        dom = None
        k = 0
        while k < n:
            if okr[k]:
                j = k
                while j < n and okr[j]:
                    j += 1
                a = (s0 + k - 1) * TWO_PI / n  # neighbouring non-closing samples bound the run
                b = (s0 + j) * TWO_PI / n
                for shift in (-TWO_PI, 0.0, TWO_PI, 2 * TWO_PI):
                    if a <= r0 + shift and r1 + shift <= b:
                        dom = (a, b)
                k = j
            else:
                k += 1
        if dom is None:
            out.append(None)
        else:
            lo, hi = P.dlo.copy(), P.dhi.copy()
            lo[1], hi[1] = dom
            out.append((lo, hi))
    return out


FLOOR_ROUNDS = 4
"""A search of a ``max`` under a field that has not closed its gap after this many rounds searches the link
floor (:mod:`.floors`) of the link largest at its incumbent (once per link): a search that certifies
sooner pays nothing for it, and by then the incumbent is near the optimum (field four-bar 22: within
1e-6 after 5 rounds), so the largest link there is the candidate for a link's own minimum."""


def _floor(Pl: Problem, pool, glb: float, ub: float, gap: float, max_boxes: int, deadline, stop_at):
    """A proved lower bound (mm) of link floor problem ``Pl`` (:mod:`.floors`) for a search (a max: its
    units are mm) with lower bound ``glb``, incumbent ``ub`` and gap ``gap``, from the floor's own search
    on the same ``pool``: to its gap (a quarter of ``gap``), or until its bound is within half the gap
    below ``ub`` (enough to close the search's gap, and to prune every box), and abandoned once its
    incumbent is below ``glb`` less half the gap (its minimum is then below the optimum by more than the
    gap: no floor from it can close it). Returns (bound, boxes it used, why its search stopped); the
    bound -inf when the link cannot be placed or its search cannot be certified at its scale (no floor,
    nothing proved)."""
    try:
        lo, hi, br = _initial_boxes(Pl, [])
        res = _search(Pl, Pl.mech, lo, hi, br, pool, gap=Pl.gap, all_optima=False, max_boxes=max_boxes,
                      batch=512, time_limit=None, deadline=deadline, stop_at=stop_at, t0=time.perf_counter(),
                      progress=None, abandon_below=glb * (1.0 - 0.5 * gap), enough=ub * (1.0 - 0.5 * gap))
    except (InfeasibleError, ScaleError) as err:
        return -math.inf, 0, f"no floor: {err}"
    return res.lower_bound, res.boxes, res.stop


LOCAL_BOXES = 8
LOCAL_SAMPLES = 64
LOCAL_EVERY = 4
LOCAL_MAX_EVERY = 16
"""Every ``LOCAL_EVERY``-th search round samples ``LOCAL_SAMPLES`` poses in each of its ``LOCAL_BOXES``
lowest boxes and polishes the best (:func:`_local`); after a local solve that does not improve the
incumbent (by a tenth of the gap) the interval doubles, up to ``LOCAL_MAX_EVERY`` rounds (back to
``LOCAL_EVERY`` after one that does), so where box centres already give the optimum (most uniform-field
searches) it costs little. The cap matters: the lowest boxes change as the search goes on, and a
solve that found nothing early can find the optimum later (without it, grid seed 29 and radial seed 25
of the bench's field four-bars, certified at 60k boxes with a solve every fourth round, stopped
uncertified, the interval doubled past the search's length)."""


def _local(P: Problem, LO, HI, BR, LB, ub, rng):
    """A local solve for the incumbent: poses drawn in the lowest boxes, the best feasible one polished
    (:func:`_polish`) from a quarter of its box's width. Box centres alone leave the incumbent first order
    above an optimum that sits on a constraint (the bed margin, a link-angle limit: the nearest feasible
    centre is half a box away), and an incumbent that high keeps boxes alive that a true optimum prunes
    and holds the gap open. Returns (value, (pose, branch set index)) when it improves on ``ub``, else None; it only ever
    reports a feasible, evaluated pose, so it changes no bound."""
    k = min(LOCAL_BOXES, len(LB))
    low = np.argpartition(LB, k - 1)[:k] if k < len(LB) else np.arange(len(LB))
    q = rng.uniform(np.repeat(LO[low], LOCAL_SAMPLES, 0), np.repeat(HI[low], LOCAL_SAMPLES, 0))
    box = np.repeat(low, LOCAL_SAMPLES)
    v = np.full(len(q), np.inf)
    for bi in np.unique(BR[low]):  # one evaluation per branch set
        r = np.flatnonzero(BR[box] == bi)
        q[r] = into_offset_box(P, q[r], P.branch_sets[bi])
        v[r] = P.evaluate_points(q[r], P.branch_sets[bi], internal=True)
    j = int(np.argmin(v))
    if not np.isfinite(v[j]):  # no feasible sample
        return None
    v, q, b = float(v[j]), q[j], box[j]
    q, v = _polish(P, q, P.branch_sets[BR[b]], v, 0.25 * (HI[b] - LO[b]), rng=rng)
    return (v, (q, int(BR[b]))) if v < ub else None


def _polish(P: Problem, q, br, value, step, iters: int = 24, rng=None, ndir: int = 8):
    """Pattern search from a feasible pose: the 2 D coordinate steps and ``ndir`` random directions both
    ways (scaled per axis by ``step``), the step halved when none improves. Only ever improves the
    (feasible) value. The random directions find descent along a constraint the optimum sits on, which
    the coordinate steps alone cannot follow (they stall where every axis move leaves the feasible set)."""
    rng = np.random.default_rng(0) if rng is None else rng
    q = np.array(q, float)
    D = len(q)
    step = np.asarray(step, float)
    floor = 1e-9 * step
    for _ in range(iters):
        dirs = rng.normal(size=(ndir, D))
        dirs = np.concatenate([np.eye(D), dirs / np.linalg.norm(dirs, axis=1, keepdims=True)])
        cand = np.clip(np.concatenate([q + dirs * step, q - dirs * step]), P.dlo, P.dhi)
        cand = into_offset_box(P, cand, br)
        v = P.evaluate_points(cand, br, internal=True)
        k = int(np.argmin(v))
        if v[k] < value:
            q, value = cand[k], float(v[k])
        else:
            step = step / 2
            if np.all(step < floor):
                break
    return q, value


ROUND_PARTS = 4
"""A search round aims at ``ROUND_PARTS * batch`` boxes (2,048 at the default batch): a round of fewer
selected boxes splits each more ways (:func:`_levels`). A round costs a fixed ~70 ms (the bound's few
hundred numpy calls) besides ~0.16 ms per box (a field four-bar here), so rounds of a few hundred boxes,
the tail of most searches, are paid for mostly by that fixed part; splitting each box in 4, 8 or 16
then costs little more than in 2, takes as many rounds fewer, and fills the workers (:class:`_Pool`).
On six field four-bars (2 workers) a target of 1,024 boxes took 44 s in all, 2,048 took 37 s and 4,096
40 s (more boxes: 1.3x)."""
MAX_LEVELS = 4

PROBE_EVERY = 4
PROBE_BOXES = 32
"""Under a field, every PROBE_EVERY rounds (once there is an incumbent) up to PROBE_BOXES of the boxes
selected are bisected along every axis in turn and the halves bounded: what each axis' split actually
gained, against what :func:`.problem.split_scores` expected, rescales the scores per axis for the rounds
after (:func:`_calibrate`; speed only). The static scores are first-order rates: under a grid field they
rated the offset's axes 10x too high against the input (random field four-bar 5: the input's split gained
17x the y axis', which the scores chose in 130 of 200 boxes: 102,460 boxes to the gap before, 28,080
after). Not for a uniform field (psi and the input only), where the static scores serve: there it cost
the Stephenson six-bars 3x the boxes at their slowest (19,664 to 64,124)."""


PROBE_MIX = 0.5
"""An axis' gain in :func:`_calibrate` is (1 - PROBE_MIX) times its smaller half's rise plus PROBE_MIX times
its larger half's: the mean. The smaller half alone (as before) rated 0 a split that prunes one half and
leaves the other's bound where it was, which halves what is left to search as surely: an axis rated 0
gets the floor multiplier and is then never split, nor measured again. Random field four-bar 13 with
an initial grid of two cells in x and y kept its y boxes 95 mm wide and its bound stuck for 200,000 boxes
(292,468 to the gap; 44,528 with the mean). On the bench's 30 field four-bars: 1,072k boxes in all with
the smaller half, 951k with one sixth of the larger, 896k with the mean, 909k with the larger alone."""


def _levels(n: int, batch: int) -> int:
    """Bisections per selected box in a round of ``n`` (1: in two; k: in 2^k parts): as many as keep the
    round within ``ROUND_PARTS * batch`` boxes, at least 1 and at most :data:`MAX_LEVELS`."""
    k = 1
    while k < MAX_LEVELS and n * 2 ** (k + 1) <= ROUND_PARTS * batch:
        k += 1
    return k


def _calibrate(P, pool, lo, hi, br, lb, score, cut, calib):
    """Per-axis multipliers of the split scores (:data:`PROBE_EVERY`): boxes [lo, hi] (branch sets ``br``,
    bounds ``lb``, scores ``score`` (n, D)) are bisected along each axis and their halves bounded; an
    axis' gain is its halves' bounds (capped at the pruning level ``cut``, past which a half is pruned),
    mixed by :data:`PROBE_MIX`, above the box's, and its multiplier is its gains' sum over its scores' sum, relative to the
    largest axis' (at least 1e-3 of it, so that every axis stays splittable). No gain anywhere, or no
    finite bound: ``calib`` is kept. Returns (multipliers (D,), boxes bounded)."""
    n, D = lo.shape
    L, H = [], []
    for a in range(D):
        mid = 0.5 * (lo[:, a] + hi[:, a])
        h1, l2 = hi.copy(), lo.copy()
        h1[:, a] = mid
        l2[:, a] = mid
        L += [lo, l2]
        H += [h1, hi]
    v = pool.eval(P, np.concatenate(L), np.concatenate(H), np.tile(br, 2 * D), cut)[0].reshape(D, 2, n)
    v = np.minimum(v, cut)
    half = (1.0 - PROBE_MIX) * v.min(axis=1) + PROBE_MIX * v.max(axis=1)  # (D, n)
    ok = np.isfinite(lb) & np.all(np.isfinite(half), axis=0)
    gain = np.maximum(half[:, ok] - lb[ok], 0.0).sum(axis=1)
    cost = score[ok].sum(axis=0)
    if not ok.any() or not np.any(gain > 0.0):
        return calib, 2 * D * n
    m = np.where(cost > 0.0, gain / np.where(cost > 0.0, cost, 1.0), 0.0)
    if not np.max(m) > 0.0:  # gains only on axes scored 0 (split to their resolution): nothing to rescale
        return calib, 2 * D * n
    return np.maximum(m / np.max(m), 1e-3), 2 * D * n


def split_boxes(lo, hi, score, levels: int = 1):
    """Bisect boxes ``levels`` times: each time along the axis of largest score (:func:`.problem.split_scores`),
    whose score then halves (its width did), so one box may be split along several axes, or twice along
    one. Returns the parts' corners (n 2^levels, D) and each part's box (index into ``lo``)."""
    lo, hi, score = np.array(lo, float), np.array(hi, float), np.array(score, float)
    parent = np.arange(len(lo))
    for _ in range(levels):
        n = len(lo)
        rows = np.arange(n)
        ax = np.argmax(score, axis=1)
        mid = 0.5 * (lo[rows, ax] + hi[rows, ax])
        score[rows, ax] *= 0.5
        lo, hi = np.concatenate([lo, lo]), np.concatenate([hi, hi])
        hi[rows, ax] = mid
        lo[n + rows, ax] = mid
        score, parent = np.concatenate([score, score]), np.concatenate([parent, parent])
    return lo, hi, parent


def parametrization(mech, Linkage):
    """The linkage with inputs chosen for the search: for a Grashof four-bar, a link that fully rotates
    (its input angle then has no toggle, where the angles' Lipschitz constants blow up)."""
    lk = Linkage.from_mechanism(mech)
    if mech.objective.kind.startswith("accuracy"):  # the accuracy model's input is the spec's
        return lk
    g = lk.grashof() if lk.n_inputs == 1 else None
    if g is not None and g.cranks and getattr(mech, "branch", None) is None and lk.inputs[0].link not in g.cranks:
        lk = Linkage.from_mechanism(mech, prefer_inputs=[g.cranks[0]])
    return lk


def _eval(P: Problem, LO, HI, BR, cut=math.inf):
    """Lower bound (inf when surely infeasible), centre value (inf when infeasible) and the split scores
    (B, D) of boxes (``cut``: :meth:`Problem.evaluate_boxes`)."""
    LB = np.full(len(LO), np.inf)
    UBX = np.full(len(LO), np.inf)
    SC = np.zeros(LO.shape)
    for bi, br in enumerate(P.branch_sets):
        idx = np.flatnonzero(BR == bi)
        if not len(idx):
            continue
        lb, bad, good, ubx, SC[idx] = P.evaluate_boxes(LO[idx], HI[idx], br, split=True, cut=cut)
        lb = np.where(bad, np.inf, lb)
        LB[idx] = lb
        live = idx[~bad]
        if ubx is not None:
            UBX[live] = ubx[~bad]
        elif len(live):
            UBX[live] = P.evaluate_points(0.5 * (LO[live] + HI[live]), br, internal=True)
    return LB, UBX, SC


def _clusters(LO, HI, UBX, ub, gap, wscale=1.0):
    """Every optimal orientation of a single link: clusters of surviving psi intervals."""
    order = np.argsort(LO[:, 0])
    lo, hi, val = LO[order, 0], HI[order, 0], UBX[order]
    groups: list[list[int]] = []
    for k in range(len(lo)):
        if groups and lo[k] <= hi[groups[-1][-1]] + 1e-12:
            groups[-1].append(k)
        else:
            groups.append([k])
    # wrap-around: merge last and first if they touch at 2 pi
    if len(groups) > 1 and abs(hi[groups[-1][-1]] - TWO_PI) < 1e-12 and abs(lo[groups[0][0]]) < 1e-12:
        groups[0] = groups.pop() + groups[0]
    out = []
    for g in groups:
        k = g[int(np.argmin(val[g]))]
        if val[k] <= ub + gap * abs(ub):
            out.append({
                "angle_deg": float(np.degrees(0.5 * (lo[k] + hi[k])) % 360.0),
                "from_deg": float(np.degrees(lo[g[0]])), "to_deg": float(np.degrees(hi[g[-1]])),
                "value": float(val[k]) * wscale,
            })
    return out


def _final_positions(P: Problem, q, br) -> dict:
    pos, ok = P.poses(q[None, :], br)
    pos = pos[0]
    if P.uniform:
        centre = 0.5 * (pos.min(0) + pos.max(0))
        pos = pos - centre + 0.5 * np.array(P.bed)
    return {j: (float(pos[k, 0]), float(pos[k, 1])) for k, j in enumerate(P.joints)}


def _infeasibility_message(P: Problem, boxes: int = 0, proved: bool = True, stop: str = "") -> str:
    """Which constraint no pose meets, how close the best sampled pose comes, and whether infeasibility is
    proved (the search showed every one of its ``boxes`` surely infeasible) or not (a limit stopped it)."""
    how = (f" (proved: all {boxes} boxes of the search are infeasible)" if proved else
           f" (NOT proved infeasible: {stop or 'the search stopped'} after {boxes} boxes without a feasible pose)")
    reason = _infeasibility_reason(P)
    if not proved and reason.startswith("constraints: no feasible pose: the constraints cannot be met together"):
        reason = "constraints: no feasible pose found"  # nothing proved: claim nothing
    return reason + how


def _infeasibility_reason(P: Problem) -> str:
    """Which constraint no pose meets, and how close the best sampled pose comes."""
    rng = np.random.default_rng(1)
    K = 20000
    best: dict = {}
    any_closed = False
    for br in P.branch_sets:
        q = np.column_stack([rng.uniform(P.dlo[k], P.dhi[k], K) for k in range(P.D)])
        pos, ok = P.poses(q, br)
        if not ok.any():
            continue
        any_closed = True
        ev = P.cons.evaluate(pos[ok], P.lk.link_angles(pos[ok]), P.uniform)
        for name, (val, lim, sense, sat) in ev.items():
            b = float(np.max(val)) if sense == ">=" else float(np.min(val))
            if name not in best:
                best[name] = (b, lim, sense)
            else:
                o = best[name][0]
                best[name] = ((max(o, b) if sense == ">=" else min(o, b)), lim, sense)
    if not any_closed:
        return "links: no pose closes the mechanism"
    worst = [(n, f"{n} (best sampled {v:.4g} vs limit {s} {lim:.4g})") for n, (v, lim, s) in best.items()
             if (s == ">=" and v < lim) or (s == "<=" and v > lim)]
    if worst:
        return f"{SPEC_FIELD.get(worst[0][0], 'constraints')}: no feasible pose: cannot meet " + ", ".join(w for _, w in worst)
    return "constraints: no feasible pose: the constraints cannot be met together (each alone can)"
