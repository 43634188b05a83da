"""Sufficient statistics of the reconstructed directions of one pass.

Everything the calibration reads from the per-event directions (l, m) of a
pass — the CP means (Eq. 4), their covariance, the pre-modulation mismatch
and its response (Sec. 3.2), the azimuthal harmonics and histogram, the
event status counts — is a function of a few sums over events. A
:class:`DirectionMoments` holds those sums; :meth:`DirectionMoments.merge`
adds the sums of two disjoint sets of events. That is what lets one pass
run over chunks of a dataset larger than memory, or over the partitions of
a cluster, and give the in-memory result to rounding.

The sums are raw (Σv, Σvvᵀ): the direction cosines are bounded by 1 and their
variances exceed their squared means, so forming a covariance from them loses
no significant digit.

The physical first harmonic of the true azimuth may depend on the zenith:
``shape`` h(θ) says how. 'flat' (h = 1) is the paper's assumption (Sec. 3.2);
'sincos' (h = sinθ cosθ) is the zenith dependence of a geomagnetic
modulation (docs/geomagnetic.md). If the true density is
f(θ)[1 + G h(θ) cos(φ + φ1)], then ⟨cosφ⟩ = ½G cosφ1 ⟨h⟩ and
⟨l⟩ = ½G cosφ1 ⟨sinθ h⟩, so the fixed-point condition of the pre-modulation
step is

    D_l = ⟨cosφ⟩ ⟨sinθ h⟩/⟨h⟩ − ⟨l⟩ = 0,   likewise D_m with sinφ and m,

which for h = 1 is Eq. 9's ⟨l⟩ = ⟨sinθ⟩⟨cosφ⟩.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.physics.harmonics import harmonic_estimates
from eascal.kernels import moments as k
from eascal.reco.reconstruction import STATUS_NAMES

# The kernel counts events per status code in a fixed number of slots.
assert k.N_STATUS == len(STATUS_NAMES), "kernels.moments.N_STATUS must count every status"

#: Zenith shapes h(sinθ) of the physical first harmonic.
SHAPES = ("flat", "sincos")
#: Harmonic orders measured in every pass.
ORDERS = (1, 2, 3)
#: Shift of the directions, in direction cosine, over which the response k
#: of the pre-modulation step is measured (see calibration.premodulation_update).
RESPONSE_SHIFT = 1e-3
# Columns of the moment vector v of the kept (sinθ > 0) events.
_L, _M, _C, _S, _SH, _H = range(6)
_IU = np.triu_indices(6)


def n_blocks(n_events: int) -> int:
    """Blocks of the sums: fixed by the number of events alone.

    >>> n_blocks(1_000), n_blocks(100_000), n_blocks(10**8)     # 4096 events each, ≤ 256
    (1, 24, 256)
    """
    return int(max(1, min(n_events // 4096, 256)))


@dataclass(frozen=True, eq=False)
class DirectionMoments:
    """Sums over the events of one pass (see the module docstring); ``sums``
    is one row of :mod:`eascal.kernels.moments`.

    Three fitted events and one that failed its fit (status 1, no direction):

    >>> status = np.array([0, 0, 0, 1], dtype=np.int8)
    >>> moments = DirectionMoments.of(status, [0.1, 0.0, -0.1, np.nan], [0.0, 0.2, 0.1, np.nan])
    >>> moments.n_ok, [round(v, 12) for v in moments.mean_lm], moments.status_counts.tolist()
    (3, [0.0, 0.1], [3, 1, 0, 0, 0, 0, 0])
    >>> moments.merge(moments).n_ok, int(moments.histogram.sum())
    (6, 3)
    """

    shape: str
    sums: np.ndarray

    @classmethod
    def of(cls, status, l, m, shape: str = "flat") -> "DirectionMoments":
        """Sums over the events with ``status`` ok (status 0)."""
        if shape not in SHAPES:
            raise ValueError(f"unknown zenith shape {shape!r}: not one of {SHAPES}")
        status = np.ascontiguousarray(status, dtype=np.int8)
        l = np.ascontiguousarray(l, dtype=np.float64)
        m = np.ascontiguousarray(m, dtype=np.float64)
        out = np.zeros((n_blocks(status.size), k.ROW))
        k.direction_sums(status, l, m, shape == "sincos", RESPONSE_SHIFT, out)
        return cls(shape, out.sum(axis=0))

    def merge(self, other: "DirectionMoments") -> "DirectionMoments":
        """The moments of both sets of events."""
        if other.shape != self.shape:
            raise ValueError("moments of different zenith shapes cannot be merged")
        return DirectionMoments(self.shape, self.sums + other.sums)

    # -- pieces of the row ---------------------------------------------------------
    def _kept(self):
        s = self.sums
        n = s[k.KEPT_N]
        total = s[k.KEPT_N + 1:k.KEPT_N + 7]
        outer = np.zeros((6, 6))
        outer[_IU] = s[k.KEPT_N + 7:k.KEPT_N + 28]
        outer = outer + np.triu(outer, 1).T
        return n, total, outer

    @property
    def status_counts(self) -> np.ndarray:
        return self.sums[k.STATUS:k.STATUS + k.N_STATUS].astype(np.int64)

    @property
    def histogram(self) -> np.ndarray:
        """Azimuth counts in 72 bins over [0, 2π)."""
        return self.sums[k.HISTOGRAM:k.HISTOGRAM + k.N_BINS].astype(np.int64)

    @property
    def n_ok(self) -> int:
        return int(self.sums[k.OK_N])

    @property
    def n_kept(self) -> int:
        return int(self.sums[k.KEPT_N])

    @property
    def mean_lm(self) -> tuple[float, float]:
        n = self.sums[k.OK_N]
        return float(self.sums[k.OK_N + 1] / n), float(self.sums[k.OK_N + 2] / n)

    def lm_covariance(self) -> np.ndarray:
        """Covariance of the sample means (⟨l⟩, ⟨m⟩): cov(l, m)/N."""
        s = self.sums[k.OK_N:k.OK_N + 6]
        n = s[0]
        mean = s[1:3] / n
        raw = np.array([[s[3], s[4]], [s[4], s[5]]])
        return (raw - n * np.outer(mean, mean)) / (n - 1) / n

    @property
    def mean_sin_theta(self) -> float:
        return float(self.sums[k.SIN] / self.sums[k.KEPT_N])

    @property
    def mean_inv_sin_theta(self) -> float:
        return float(self.sums[k.SIN + 1] / self.sums[k.KEPT_N])

    def shape_ratio(self) -> float:
        """⟨sinθ h⟩/⟨h⟩ of the directions: ⟨sinθ⟩ for the flat shape."""
        _, total, _ = self._kept()
        return float(total[_SH] / total[_H])

    def mismatch(self, which: int | None = None) -> tuple[float, float]:
        """(D_l, D_m) of the directions (``which`` None) or of the directions
        shifted by +δ, −δ in l, +δ, −δ in m (``which`` 0-3), δ = RESPONSE_SHIFT."""
        if which is None:
            n, total, _ = self._kept()
            v = total / n
        else:
            row = self.sums[k.SHIFTED + 7 * which:k.SHIFTED + 7 * which + 7]
            v = row[1:] / row[0]
        ratio = v[_SH] / v[_H]
        return float(v[_C] * ratio - v[_L]), float(v[_S] * ratio - v[_M])

    def response(self) -> tuple[float, float]:
        """k_l = −∂D_l/∂L, k_m = −∂D_m/∂M by central differences over ±δ."""
        k_l = (self.mismatch(1)[0] - self.mismatch(0)[0]) / (2.0 * RESPONSE_SHIFT)
        k_m = (self.mismatch(3)[1] - self.mismatch(2)[1]) / (2.0 * RESPONSE_SHIFT)
        return k_l, k_m

    def fixed_point_covariance(self, response) -> np.ndarray:
        """Covariance of the pre-modulation fixed point ε = D/k by the delta
        method: D's influence is q = β·v over the kept events' vectors v."""
        n, total, outer = self._kept()
        v = total / n
        cov = (outer - n * np.outer(v, v)) / (n - 1)
        ratio = v[_SH] / v[_H]
        beta = np.zeros((2, 6))
        beta[0, [_L, _C, _SH, _H]] = (1.0, -ratio, -v[_C] / v[_H], v[_C] * ratio / v[_H])
        beta[1, [_M, _S, _SH, _H]] = (1.0, -ratio, -v[_S] / v[_H], v[_S] * ratio / v[_H])
        scale = 1.0 / np.asarray(response, dtype=float)
        return (beta @ cov @ beta.T) * np.outer(scale, scale) / n

    def harmonics(self):
        """Azimuthal harmonics 1-3 (as harmonics.harmonics_of_directions)."""
        h = np.zeros((max(ORDERS) + 1, 5))
        h[1:] = self.sums[k.HARMONIC:k.HARMONIC + 15].reshape(3, 5)
        return harmonic_estimates(h, self.n_kept, ORDERS)
