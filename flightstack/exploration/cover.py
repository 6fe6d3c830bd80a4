"""Greedy (and greedy-randomised) set cover over viewpoint visibility sets, in numba.

Shared by TARE's GRASP construction (``tare``) and the omniscient tour (``omniscient``).
Sets come as CSR (``indptr``, ``ids``): set ``k`` holds the element ids
``ids[indptr[k]:indptr[k + 1]]`` in ``[0, n_elements)``. Each step adds the set with the
largest marginal gain or, with a restricted candidate list of size ``rcl_size`` > 1, one of
the ``rcl_size`` best chosen by a pre-drawn uniform number (so the caller's
``np.random.Generator`` stays the only source of randomness). Gains are kept exact
incrementally through the inverse index (element -> sets), so a whole construction costs
O(total set sizes).

Chvatal, "A greedy heuristic for the set-covering problem" (1979); Feo and Resende,
"Greedy randomized adaptive search procedures" (1995).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Cover:
    """The sets chosen by one construction.

    Attributes:
        chosen: (k,) indices of the chosen sets, in the order they were added.
        step: (n_elements,) the position in ``chosen`` of the set that first covered each
            element, -1 where none did (or it was covered beforehand).
        covered: Elements covered after the construction, the initial ones included.
    """

    chosen: IntArray
    step: IntArray
    covered: int


@numba.njit(cache=True)
def _inverse(indptr: IntArray, ids: IntArray, n_elements: int) -> tuple[IntArray, IntArray]:
    counts = np.zeros(n_elements + 1, dtype=np.int64)
    for e in range(ids.shape[0]):
        counts[ids[e] + 1] += 1
    ptr = np.cumsum(counts)
    fill = ptr[:-1].copy()
    owners = np.empty(ids.shape[0], dtype=np.int64)
    for k in range(indptr.shape[0] - 1):
        for e in range(indptr[k], indptr[k + 1]):
            owners[fill[ids[e]]] = k
            fill[ids[e]] += 1
    return ptr, owners


@numba.njit(cache=True)
def _top(gains: IntArray, size: int, min_gain: int) -> tuple[IntArray, int]:
    """Indices of the ``size`` largest gains >= ``min_gain`` (ties to the lower index)."""
    top = np.full(size, -1, dtype=np.int64)
    count = 0
    for k in range(gains.shape[0]):
        g = gains[k]
        if g < min_gain or (count == size and g <= gains[top[size - 1]]):
            continue
        pos = min(count, size - 1)
        while pos > 0 and gains[top[pos - 1]] < g:
            top[pos] = top[pos - 1]
            pos -= 1
        top[pos] = k
        count = min(count + 1, size)
    return top, count


@numba.njit(cache=True)
def _construct(
    indptr: IntArray,
    ids: IntArray,
    ptr: IntArray,
    owners: IntArray,
    covered0: BoolArray,
    need: int,
    min_gain: int,
    max_sets: int,
    rcl_size: int,
    draws: FloatArray,
) -> tuple[IntArray, IntArray, int]:
    covered = covered0.copy()
    step = np.full(covered.shape[0], -1, dtype=np.int64)
    gains = np.zeros(indptr.shape[0] - 1, dtype=np.int64)
    for k in range(gains.shape[0]):
        for e in range(indptr[k], indptr[k + 1]):
            if not covered[ids[e]]:
                gains[k] += 1
    n_cov = 0
    for i in range(covered.shape[0]):
        if covered[i]:
            n_cov += 1
    chosen = np.empty(max_sets, dtype=np.int64)
    n_chosen = 0
    while n_chosen < max_sets and n_cov < need:
        top, count = _top(gains, rcl_size, min_gain)
        if count == 0:
            break
        pick = top[min(int(draws[n_chosen] * count), count - 1)]
        chosen[n_chosen] = pick
        for e in range(indptr[pick], indptr[pick + 1]):
            cell = ids[e]
            if not covered[cell]:
                covered[cell] = True
                step[cell] = n_chosen
                n_cov += 1
                for j in range(ptr[cell], ptr[cell + 1]):
                    gains[owners[j]] -= 1
        n_chosen += 1
    return chosen[:n_chosen].copy(), step, n_cov


@dataclass(frozen=True, eq=False)
class SetSystem:
    """Visibility sets with their inverse index, built once and covered many times.

    Attributes:
        indptr: (n_sets + 1,) CSR offsets.
        ids: Element ids of all sets, concatenated.
        n_elements: Size of the element universe.
    """

    indptr: IntArray
    ids: IntArray
    n_elements: int
    _ptr: IntArray = field(init=False, repr=False)
    _owners: IntArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Check the CSR structure and build the inverse index."""
        if self.indptr.ndim != 1 or self.indptr.shape[0] < 1 or self.indptr[-1] != self.ids.size:
            raise InvalidInput("SetSystem: indptr does not describe ids")
        if self.ids.size and (self.ids.min() < 0 or self.ids.max() >= self.n_elements):
            raise InvalidInput("SetSystem: element id out of range")
        ptr, owners = _inverse(self.indptr, self.ids, self.n_elements)
        object.__setattr__(self, "_ptr", ptr)
        object.__setattr__(self, "_owners", owners)

    @property
    def n_sets(self) -> int:
        """Number of sets."""
        return int(self.indptr.shape[0] - 1)

    def cover(
        self,
        *,
        need: int,
        min_gain: int = 1,
        max_sets: int | None = None,
        covered0: BoolArray | None = None,
        rcl_size: int = 1,
        draws: FloatArray | None = None,
    ) -> Cover:
        """One (randomised) greedy construction.

        Args:
            need: Stop once this many elements are covered (initial ones included).
            min_gain: Stop when no set adds at least this many elements.
            max_sets: Cap on the number of sets (all by default).
            covered0: (n_elements,) bool, elements covered beforehand.
            rcl_size: Restricted candidate list size; 1 is the pure greedy.
            draws: Uniform numbers in [0, 1), one per step, that pick within the list
                (zeros when None: the best set).

        Returns:
            The construction.
        """
        k = self.n_sets if max_sets is None else max_sets
        c0 = np.zeros(self.n_elements, np.bool_) if covered0 is None else covered0.astype(np.bool_)
        u = np.zeros(k) if draws is None else np.asarray(draws, dtype=np.float64)
        if u.shape[0] < k:
            raise InvalidInput(f"need {k} draws, got {u.shape[0]}")
        chosen, step, n_cov = _construct(
            self.indptr,
            self.ids,
            self._ptr,
            self._owners,
            c0,
            need,
            max(1, min_gain),
            k,
            max(1, rcl_size),
            u,
        )
        return Cover(chosen=chosen, step=step, covered=int(n_cov))
