"""The paper's two TT settings matched to a reference result (TT(1), TT(2) against the N-SVD).

Each setting gets a TT-SVD at about its own tolerance, then a search by TT rounding (no pass
over the dense data except to measure errors, through the caller's ``measure``):

- TT(1), the smallest TT at least as accurate as the reference: one TT-SVD just inside the
  reference's error (TT-SVD's error is exact, so this is the first feasible tolerance; a
  second, tighter one only when the stored dtype's rounding pushed it over), then regula
  falsi on the rounding tolerance over real roundings, against the error predicted from
  the TT-SVD's and the rounding's discarded singular values; the pick is measured (usually
  the only error measured: a measurement costs a third of the TT-SVD at 64 texels) and the
  measurement corrects the prediction for a second pick when it moves the allowance.
- TT(2), the most accurate TT within the reference's size: when TT(1)'s train is already
  larger, a bisection on its roundings. Otherwise a model of size against error,
  ``nbytes ~ err^-p``, fitted on roundings of TT(1)'s train, gives the tolerance of a TT-SVD
  a little larger than the budget (taken as it is when it came out just under; refitted on
  the TT-SVDs' own points when far under), whose roundings are then bisected on the size
  predicted from its bond spectra (a real rounding at the pick; real ones bisected only
  when that one is still too large).

TT(2)'s bisections run on a model (:func:`~ttcore.decompositions.tt.rounding.predict_rounding`)
because a real rounding of its 64-texel train costs about a tenth of a TT-SVD: ten of them
per row were most of the 3-4x one TT-SVD that the rows took. TT(1)'s roundings are of a
smaller train (a fiftieth of its TT-SVD each); its cost was the measured errors (five, for
a bisection on measured errors after 22bec50: 2.97x one TT-SVD in CPU time).

A tighter first TT-SVD with both found by rounding - the earlier way - costs a TT-SVD near
full rank at full size (corduroy 256: 1540-1790 s a row against 150-250 s for one TT-SVD).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ...methods import Matched
from ...progress import ProgressCallback, report, scaled
from .rounding import bond_spectra, predict_rounding
from .svd import tt_svd
from .train import TensorTrain

__all__ = ["match_train"]

#: TT(1)'s TT-SVD runs at this share of the reference's error (room for the stored dtype).
_TT1_MARGIN = 0.99
#: TT(2)'s TT-SVD aims at this multiple of the reference's size (room for the size model:
#: one too large is rounded down for little, one too small needs another TT-SVD). At 1.4
#: the 32 corduroy's TT-SVD ran at eps 0.0096 for a TT(2) at 0.017 (3.8x one TT-SVD).
_TT2_OVERSHOOT = 1.15
#: A TT-SVD train for TT(2) within this share of the reference's size is taken as it is;
#: below it, another TT-SVD (refitted size model) is worth its cost.
_TT2_ACCEPT = 0.9
#: ``p`` of ``nbytes ~ err^-p`` for TT-SVDs before two of them are known (corduroy 32 and
#: 64 of generator 3: 2.3 and 2.5; of the recalibrated generator, 32: 2.9 between TT(1) and
#: TT(2); lower is the safe side: a TT-SVD too large is rounded down).
_SVD_SLOPE = 2.5


class _Clock:
    """Wall and CPU seconds since it was made."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def _bisect_eps(good: float, bad: float, pred: Callable[[float], bool], steps: int,
                floor: float) -> tuple[float, float]:
    """Geometric bisection keeping ``pred(good)`` true and ``pred(bad)`` false.

    ``good`` or ``bad`` may be 0 (the untruncated TT); ``floor`` stands in for
    0 in the geometric mean. Returns the final ``(good, bad)`` bracket.
    """
    for _ in range(steps):
        mid = math.sqrt(max(good, floor) * max(bad, floor))
        if pred(mid):
            good = mid
        else:
            bad = mid
    return good, bad


class _Roundings:
    """Roundings of one TT-SVD train, memoised by eps (relative to ``||tt0||``), and their
    measured errors.

    Each rounding starts from the computed rounding with the next smaller eps (far cheaper
    than from ``tt0``), asking only for the remaining part of the tolerance; ``drift`` tracks
    the distance to ``tt0`` (each step's exactly, from its discarded singular values; the
    steps added as orthogonal). TT(2)'s search bisects on :meth:`modelled` first - ranks and
    drift predicted from ``tt0``'s bond spectra (one SVD sweep, then free) - and rounds for
    real only at the picks; TT(1)'s runs on real roundings and :meth:`predicted`.
    """

    def __init__(self, tt0: TensorTrain, e0: float, storage: str, target_error: float,
                 measure: Callable[[Any], Mapping[str, float]],
                 progress: ProgressCallback | None) -> None:
        self.tt0, self.e0, self.storage, self.target = tt0, e0, storage, target_error
        #: ``||tt0|| / ||A||``: the TT-SVD's train is a projection of the array
        self.scale = math.sqrt(max(0.0, 1.0 - e0 * e0))
        self.rounded: dict[float, tuple[TensorTrain, float, float]] = {0.0: (tt0, 0.0, 0.0)}
        self.measured: dict[float, Mapping[str, float]] = {}
        self._measure, self._progress = measure, progress
        self._spectra: list[np.ndarray] | None = None

    def modelled(self, eps: float) -> tuple[int, float]:
        """``(nbytes, predicted error)`` of the rounding at ``eps`` from the bond spectra."""
        if self._spectra is None:
            self._spectra = bond_spectra(self.tt0)
        ranks, drift = predict_rounding(self._spectra, eps)
        r = (1, *ranks, 1)
        params = sum(r[k] * c.shape[1] * r[k + 1] for k, c in enumerate(self.tt0.cores))
        return params * np.dtype(self.storage).itemsize, math.hypot(self.e0, drift)

    def rounding(self, eps: float) -> tuple[TensorTrain, float, float]:
        """``(train, rounding seconds along the chain, drift)`` at ``eps``."""
        if eps not in self.rounded:
            src_eps = max(e for e in self.rounded if e < eps)
            src, t_src, d_src = self.rounded[src_eps]
            t = time.perf_counter()
            r = src.round(eps=math.sqrt(max(0.0, eps * eps - d_src * d_src)))
            drift = math.hypot(d_src, float(getattr(r, "rounding_error", 0.0) or 0.0))
            self.rounded[eps] = (r, t_src + time.perf_counter() - t, drift)
        return self.rounded[eps]

    def nbytes(self, eps: float) -> int:
        return int(self.rounding(eps)[0].nbytes(self.storage))

    def ranks(self, eps: float) -> tuple[int, ...]:
        return tuple(int(k) for k in self.rounding(eps)[0].ranks)

    def drift(self, eps: float) -> float:
        """``||tt0 - r|| / ||tt0||`` of the rounding at ``eps`` (exact unless chained)."""
        return self.rounding(eps)[2]

    def predicted(self, eps: float) -> float:
        """The rounding's error against the array, both parts added as orthogonal."""
        return math.hypot(self.e0, self.scale * self.drift(eps))

    def allowance(self, excess: float = 0.0) -> float:
        """The largest drift whose predicted error, plus ``excess`` (squared), is within
        the target."""
        room2 = self.target ** 2 - self.e0 ** 2 - excess
        return math.sqrt(room2) / self.scale if room2 > 0 and self.scale > 0 else 0.0

    def errors(self, eps: float) -> Mapping[str, float]:
        if eps not in self.measured:
            r = self.rounding(eps)[0]
            report(self._progress, 0.6 + 0.2 * min(1.0, len(self.measured) / 6),
                   f"measuring TT ranks {tuple(int(k) for k in r.ranks)}")
            self.measured[eps] = self._measure(r)
        return self.measured[eps]

    def accurate(self, eps: float) -> bool:
        return self.errors(eps)["relative_error"] <= self.target


def _svd(array: np.ndarray, order: tuple[int, ...], eps: float,
         progress: ProgressCallback | None, lo: float, hi: float
         ) -> tuple[TensorTrain, float, tuple[float, float]]:
    """One TT-SVD at ``eps``: ``(train, its measured error, (wall, CPU) seconds)``."""
    report(progress, lo, f"TT-SVD at eps {eps:.3g}")
    clock = _Clock()
    tt = tt_svd(array, eps, order=order, progress=scaled(progress, lo, hi))
    return tt, float(tt.error) if tt.error is not None else eps, clock.lap()


def _fit_drift(drift: Callable[[float], float], ranks: Callable[[float], tuple[int, ...]],
               allowed: float, lo: float, hi: float | None, steps: int
               ) -> tuple[float, float | None]:
    """The bracket ``(lo, hi)`` of rounding tolerances with ``drift(lo) <= allowed <
    drift(hi)`` (``hi`` None: none above ``lo`` found yet), narrowed until the two roundings'
    ranks differ in one unit (no rounding lies between them) or ``steps`` roundings.

    ``drift`` grows with ``eps`` and stays at most ``eps``, so ``allowed`` itself is feasible
    and the steps above it follow the ratio ``allowed / drift`` seen there (its power
    doubling while the ranks do not change, at most 4x a step); once bracketed, steps
    interpolate in ``log drift`` against ``log eps`` (regula falsi), kept inside the
    bracket's inner 80 %.
    """
    power = 1.0  # doubles while the steps up leave the ranks as they were
    for _ in range(steps):
        if hi is not None and (hi <= lo * 1.0005 or sum(
                abs(a - b) for a, b in zip(ranks(lo), ranks(hi), strict=True)) <= 1):
            break
        d_lo = drift(lo)
        if hi is None:
            e = lo * min(4.0, max(1.02, allowed / d_lo if d_lo > 0 else 2.0) ** power)
        else:
            d_hi = drift(hi)
            t = (math.log(allowed / d_lo) / math.log(d_hi / d_lo)
                 if d_lo > 0 and d_hi > d_lo else 0.5)
            e = lo * (hi / lo) ** min(0.9, max(0.1, t))
        if drift(e) <= allowed:
            power = 2 * power if ranks(e) == ranks(lo) else 1.0
            lo = e
        else:
            hi = e
    return lo, hi


def _tt1(array: np.ndarray, order: tuple[int, ...], target_error: float, storage: str,
         measure: Callable[[Any], Mapping[str, float]], progress: ProgressCallback | None,
         steps: int) -> tuple[_Roundings, float, dict[str, Any]]:
    """TT(1): ``(its ladder, its rounding eps, its record)``.

    A rounding ``r`` of the TT-SVD train ``tt0`` is predicted to measure
    ``||A - r||^2 = ||A - tt0||^2 + ||tt0 - r||^2`` (relative to ``||A||``): both terms are
    exact (the TT-SVD's and the rounding's discarded singular values); the cross term
    ``2 <A - tt0, tt0 - r>`` and the stored dtype's rounding are not, and are small (the
    64 corduroy: ``1e-6`` of ``||A||^2`` against ``7.5e-3``). The search runs on real
    roundings of ``tt0`` (a small fraction of a TT-SVD each) against that prediction, then
    measures its pick; the measurement corrects the prediction (its excess, squared) and the
    search goes on from the bracket it had when the correction moves the allowance - a new
    pick is measured before it counts. Usually one error is measured.
    """
    clock = _Clock()
    eps_svd, runs, t_svd, c_svd = target_error * _TT1_MARGIN, 0, 0.0, 0.0
    while True:
        tt0, e0, (t, c) = _svd(array, order, eps_svd, progress, 0.05 + 0.1 * runs,
                               0.15 + 0.1 * runs)
        t_svd, c_svd, runs = t_svd + t, c_svd + c, runs + 1
        ladder = _Roundings(tt0, e0, storage, target_error, measure, progress)
        report(progress, 0.3, "searching TT(1): smallest TT at the reference's PSNR")
        lo: float | None = None  # the bracket: lo fits the allowance, hi does not
        hi: float | None = None
        excess = 0.0  # measured minus predicted squared error, from the last measurement
        for _ in range(3):
            allowed = ladder.allowance(excess)
            pick = 0.0
            if allowed > 0:
                if lo is None or ladder.drift(lo) > allowed:
                    lo = allowed  # a rounding at eps drifts at most eps
                if hi is not None and ladder.drift(hi) <= allowed:
                    lo, hi = hi, None
                if hi is not None and hi <= lo:
                    hi = None
                lo, hi = _fit_drift(ladder.drift, ladder.ranks, allowed, lo, hi, steps)
                pick = lo
            if pick in ladder.measured:
                break
            err = float(ladder.errors(pick)["relative_error"])
            excess = err * err - ladder.predicted(pick) ** 2
            if err <= target_error:
                # go on only when the correction lets the next larger rounding in
                if hi is None or ladder.drift(hi) > ladder.allowance(excess):
                    break
            elif pick > 0:
                lo, hi = None, pick
            else:
                break
        ok = [e for e in ladder.measured if ladder.accurate(e)]
        if ok or ladder.accurate(0.0) or runs == 3:
            break
        # the stored dtype's rounding took even the train over: tighten by the excess
        eps_svd *= _TT1_MARGIN * target_error / float(ladder.errors(0.0)["relative_error"])
    ok = ok or [0.0]
    eps1 = min(ok, key=lambda e: (ladder.nbytes(e), -e))
    wall, cpu = clock.lap()
    return ladder, eps1, {"eps_svd": eps_svd, "t_svd_s": t_svd, "t_svd_cpu_s": c_svd,
                          "tt_svd_runs": runs, "t_row_s": wall, "t_row_cpu_s": cpu}


def _size_slope(a: tuple[float, int], b: tuple[float, int], lo: float = 1.0,
                hi: float = 8.0) -> float:
    """``p`` of ``nbytes ~ err^-p`` through two ``(err, nbytes)`` points, kept in
    ``[lo, hi]`` (a flat or noisy fit must send the next TT-SVD neither to full rank nor
    nowhere)."""
    (e_a, n_a), (e_b, n_b) = sorted((a, b))
    if e_a <= 0 or e_b <= e_a * 1.0001 or n_a <= n_b:
        return 2.0
    return min(hi, max(lo, math.log(n_a / n_b) / math.log(e_b / e_a)))


def _fit_size(ladder: _Roundings, target_nbytes: int, steps: int) -> float:
    """The smallest rounding eps whose real rounding fits ``target_nbytes`` (the train at 0
    does not), to 2 % of the size: a first pick from the modelled sizes (free), then
    regula falsi on ``log nbytes`` against ``log eps`` between real roundings.

    The model overstates sizes (a truncation shrinks the later bonds' spectra: the 32
    corduroy's third bond, 144 modelled against 93 real), so its pick fits, a little loose.
    """
    floor = max(ladder.e0, 1e-6 * ladder.target) / 10
    good = max(2 * ladder.target, ladder.e0)
    while ladder.modelled(good)[0] > target_nbytes and good < 0.5:
        good *= 2
    e, _ = _bisect_eps(good, 0.0, lambda e: ladder.modelled(e)[0] <= target_nbytes, steps,
                       floor)
    bad = 0.0
    for _ in range(steps):
        n = ladder.nbytes(e)
        if n <= target_nbytes:
            good = e
            if n >= 0.98 * target_nbytes:
                break
        else:
            bad = e
        if good <= max(bad, floor) * 1.01:
            break
        lo = max(bad, floor)
        n_lo, n_hi = ladder.nbytes(lo) if bad else None, ladder.nbytes(good)
        if n_lo is None or n_lo <= n_hi:  # no real point below yet: halve the distance
            e = math.sqrt(lo * good) if bad else good / 1.25
            continue
        t = math.log(n_lo / target_nbytes) / math.log(n_lo / n_hi)
        e = lo * (good / lo) ** min(0.9, max(0.1, t))
    if ladder.nbytes(good) > target_nbytes:  # even the model's bracket end was too large
        good, _ = _bisect_eps(2 * good + 0.5, good, lambda e: ladder.nbytes(e) <= target_nbytes,
                              steps, floor)
    return good


def _tt2(array: np.ndarray, order: tuple[int, ...], first: _Roundings, eps_first: float,
         target_nbytes: int, progress: ProgressCallback | None, steps: int
         ) -> tuple[_Roundings, float, dict[str, Any]]:
    """TT(2) from TT(1)'s ladder ``first`` (made by one TT-SVD at ``eps_first``)."""
    clock = _Clock()
    ladder, eps_svd, runs, t_svd, c_svd = first, eps_first, 0, 0.0, 0.0
    if first.nbytes(0.0) <= target_nbytes:
        # the size model nbytes ~ err^-p through TT(1)'s train with a prior slope, then
        # through the last two TT-SVDs
        tight, loose, p = (first.e0, first.nbytes(0.0)), None, _SVD_SLOPE
        while runs < 3 and ladder.e0 > 0 and (
                runs == 0 or ladder.nbytes(0.0) < _TT2_ACCEPT * target_nbytes):
            want = _TT2_OVERSHOOT * target_nbytes
            eps_svd = min(0.99 * tight[0], tight[0] * (tight[1] / want) ** (1.0 / p))
            tt, e, (t, c) = _svd(array, order, eps_svd, progress, 0.45 + 0.1 * runs,
                                 0.55 + 0.1 * runs)
            t_svd, c_svd, runs = t_svd + t, c_svd + c, runs + 1
            ladder = _Roundings(tt, e, first.storage, first.target, first._measure, progress)
            tight, loose = (e, ladder.nbytes(0.0)), tight
            p = _size_slope(tight, loose)
    report(progress, 0.6, "searching TT(2): best PSNR at the reference's size")
    eps2 = 0.0  # the train itself, when it fits
    if ladder.nbytes(0.0) > target_nbytes:
        eps2 = _fit_size(ladder, target_nbytes, steps)
    ladder.errors(eps2)
    wall, cpu = clock.lap()
    return ladder, eps2, {"eps_svd": eps_svd, "t_svd_s": t_svd, "t_svd_cpu_s": c_svd,
                          "tt_svd_runs": runs, "t_row_s": wall, "t_row_cpu_s": cpu,
                          "tt2_at_tucker_size": bool(ladder.nbytes(0.0) > target_nbytes)}


def match_train(array: np.ndarray, *, order: tuple[int, ...], target_error: float,
                target_nbytes: int, storage: str,
                measure: Callable[[Any], Mapping[str, float]],
                progress: ProgressCallback | None, steps: int = 10) -> tuple[Matched, Matched]:
    """TT(1), the smallest TT whose measured error is at most ``target_error``, and TT(2),
    the TT with the best error within ``target_nbytes`` (at ``storage``); see
    :func:`ttcore.codec.match`. ``measure(train)`` returns the measured errors of a train.

    Each result's settings record its rounding ``eps``, its TT-SVD's ``eps_svd`` and the
    search: ``t_row_s`` / ``t_row_cpu_s`` (wall / CPU seconds of everything the row needed;
    TT(2)'s include TT(1)'s TT-SVD, which its size model starts from), ``t_svd_s`` (its
    TT-SVDs), ``tt_svd_runs`` (TT-SVDs of its own), ``roundings_tried``, ``errors_measured``.
    """
    first, eps1, rec1 = _tt1(array, order, target_error, storage, measure, progress, steps)
    second, eps2, rec2 = _tt2(array, order, first, rec1["eps_svd"], target_nbytes, progress,
                              steps)
    if second is first:   # TT(2) rounded TT(1)'s train: its TT-SVD is TT(2)'s too
        rec2.update(t_svd_s=rec1["t_svd_s"], t_svd_cpu_s=rec1["t_svd_cpu_s"])
    # TT(2)'s search starts from TT(1)'s TT-SVD (its size model or its train): count it
    rec2["t_row_s"] += rec1["t_svd_s"]
    rec2["t_row_cpu_s"] += rec1["t_svd_cpu_s"]
    tt2_at_size = rec2.pop("tt2_at_tucker_size")
    out = []
    for ladder, eps, rec in ((first, eps1, rec1), (second, eps2, rec2)):
        r, t_round, _ = ladder.rounding(eps)
        stats = {"roundings_tried": len(ladder.rounded), "errors_measured":
                 len(ladder.measured), "tt2_at_tucker_size": tt2_at_size}
        out.append(Matched(r, rec["t_svd_s"] + t_round, ladder.errors(eps),
                           {"eps": eps, **rec}, stats))
    return out[0], out[1]
