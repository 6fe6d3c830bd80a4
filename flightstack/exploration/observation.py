"""The policy's observation: the paper's 5-channel map tensor and its Eq. 1 frontier features.

This is the one encoder the trainer, the evaluator and the flying runtime share (paper
section 4.1; the reference's deviations are in reference_spec.md 4 and are fixed here).

Map tensor ``map_u8`` (5, S, S) uint8, S = ``ObservationSpec.size``:

* 0 free, 1 occupied, 2 unknown: 255 where the sampled cell has that state (any state other
  than unknown and free counts as occupied), else 0;
* 3 frontiers: a Gaussian of amplitude 255 (truncated to uint8) at every frontier's goal point,
  combined by element-wise max; 4 agent: the same at the agent's position.

Geometry. Output row = grid row (grows with y), output col = grid col (grows with x): no
transposition or rotation, unlike the reference. A non-square grid is first padded with
UNKNOWN cells at its far (high row, high col) sides to an N x N square, N = max(rows, cols),
so the grid origin stays at pixel (0, 0). The square is resampled to S x S by nearest
neighbour: output pixel i samples cell ``floor((i + 0.5) * N / S)``, so pixel i covers the
world strip ``[i, i + 1) * N * res / S`` from the origin. Gaussians are stamped on the output
pixel that contains their world point, so they register exactly with channels 0-2 at any
input size (the reference's 50x50 misregistration, reference_spec.md 4.1, is gone). Sigmas
are in *output* pixels, so the tensor looks the same at every map size; patches reach 3 sigma.

Features ``features`` (K, 5) float32, K = ``max_frontiers``, Eq. 1 with the true distance:
``[xf/L, yf/L, |f - a| / (sqrt(2) L), xa/L, ya/L]``, x and y measured from the grid origin, L
the padded square's side in metres (N * res), the agent clamped into the grid; all values lie
in [0, 1] and do not depend on the resolution. A frontier's point is its ``goal_xy``.
With more than K frontiers the K nearest to the agent (Euclidean; ties to the lower input
index) are kept, in input order; ``frontier_index`` maps each row back to the input list (-1
for padding rows, whose features are 0 and ``mask`` False). Channel 3 still shows every
frontier: it is map information, the token list is the action set.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.mapping import CellState

OBS_VERSION: Final[str] = "fs-obs-1"
CHANNELS: Final[int] = 5
FEATURE_DIM: Final[int] = 5
CH_FREE, CH_OCCUPIED, CH_UNKNOWN, CH_FRONTIER, CH_AGENT = range(CHANNELS)

U8Array = npt.NDArray[np.uint8]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class ObservationSpec:
    """The observation layout a policy was trained on; the runtime refuses any other.

    Attributes:
        version: Layout version of this encoder; bump it when the encoding changes.
        size: Side S of the map tensor, pixels.
        channels: Map channels (5: free, occupied, unknown, frontier, agent).
        max_frontiers: K, the number of frontier token rows (padded, masked).
        feature_dim: Features per frontier (5, Eq. 1).
        frontier_sigma_cells: Frontier Gaussian sigma, in output pixels.
        agent_sigma_cells: Agent Gaussian sigma, in output pixels.
    """

    version: str = OBS_VERSION
    size: int = 200
    channels: int = CHANNELS
    max_frontiers: int = 64
    feature_dim: int = FEATURE_DIM
    frontier_sigma_cells: float = 3.0
    agent_sigma_cells: float = 3.0

    def __post_init__(self) -> None:
        """Validate the fields."""
        if not isinstance(self.version, str) or not self.version:
            raise ConfigError("ObservationSpec.version must be a non-empty string")
        for name in ("size", "channels", "max_frontiers", "feature_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ObservationSpec.{name} must be a positive int, got {value!r}")
        if self.channels != CHANNELS or self.feature_dim != FEATURE_DIM:
            raise ConfigError(
                f"this encoder makes {CHANNELS} channels and {FEATURE_DIM} features, got "
                f"{self.channels} and {self.feature_dim}"
            )
        for name in ("frontier_sigma_cells", "agent_sigma_cells"):
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"ObservationSpec.{name} must be finite and > 0, got {value!r}")
            # 3 and 3.0 are equal specs: store a float so their JSON and fingerprint agree.
            object.__setattr__(self, name, float(value))

    def to_json(self) -> str:
        """Canonical JSON of every field (sorted keys, no spaces): for model metadata."""
        return json.dumps(dataclasses.asdict(self), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> ObservationSpec:
        """Parse ``to_json`` output.

        Raises:
            ConfigError: Not a JSON object with exactly this class's fields, or invalid values.
        """
        try:
            data: Any = json.loads(text)
        except (json.JSONDecodeError, TypeError) as exc:
            raise ConfigError(f"ObservationSpec JSON is malformed: {exc}") from exc
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(data, dict) or set(data) != names:
            got = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise ConfigError(f"ObservationSpec JSON needs exactly {sorted(names)}, got {got}")
        return cls(**data)

    def fingerprint(self) -> str:
        """Stable SHA-256 hex digest of ``to_json()``; any field change changes it."""
        return hashlib.sha256(self.to_json().encode("utf-8")).hexdigest()


@dataclass(frozen=True, eq=False)
class Observation:
    """One encoded observation; arrays are read-only.

    Attributes:
        map_u8: uint8 (5, S, S) map tensor, 0..255 (see the module docstring).
        features: float32 (K, 5) Eq. 1 frontier features, zero rows for padding.
        mask: bool (K,), True for rows holding a frontier.
        frontier_index: int64 (K,), index of each row's frontier in the input list, -1 for
            padding.
    """

    map_u8: U8Array
    features: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    frontier_index: IntArray

    @property
    def num_frontiers(self) -> int:
        """Number of valid (unmasked) frontier rows."""
        return int(self.mask.sum())


@functools.lru_cache(maxsize=32)
def _sample_index(n: int, size: int) -> IntArray:
    """Nearest-neighbour source index of each of ``size`` output pixels over ``n`` cells."""
    out = ((2 * np.arange(size, dtype=np.int64) + 1) * n) // (2 * size)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _gaussian_patch(sigma: float) -> U8Array:
    """Square uint8 patch of half-width ceil(3 sigma), 255 * exp(-d² / 2 sigma²) truncated."""
    reach = math.ceil(3.0 * sigma)
    d = np.arange(-reach, reach + 1, dtype=np.float64)
    patch = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2.0 * sigma**2))
    out = (patch * 255.0).astype(np.uint8)
    out.flags.writeable = False
    return out


def _stamp(channel: U8Array, patch: U8Array, row: int, col: int) -> None:
    """Max-combine ``patch`` centred on (row, col) into ``channel``, clipped at the borders."""
    reach = patch.shape[0] // 2
    size = channel.shape[0]
    r0, r1 = max(row - reach, 0), min(row + reach + 1, size)
    c0, c1 = max(col - reach, 0), min(col + reach + 1, size)
    window = channel[r0:r1, c0:c1]
    pr, pc = r0 - row + reach, c0 - col + reach
    np.maximum(window, patch[pr : pr + r1 - r0, pc : pc + c1 - c0], out=window)


def _check_states(states: npt.ArrayLike, spec: GridSpec) -> npt.NDArray[np.integer]:
    arr = np.asarray(states)
    if arr.shape != spec.shape or not np.issubdtype(arr.dtype, np.integer):
        raise InvalidInput(
            f"states must be an integer array of shape {spec.shape}, got {arr.dtype} {arr.shape}"
        )
    return arr


def _map_channels(grid: npt.NDArray[np.integer], size: int, out: U8Array) -> None:
    """Write channels 0-2 of ``out`` from the padded, resampled grid."""
    n = max(grid.shape)
    if grid.shape != (n, n):
        square = np.full((n, n), CellState.UNKNOWN, dtype=grid.dtype)
        square[: grid.shape[0], : grid.shape[1]] = grid
        grid = square
    if n != size:
        index = _sample_index(n, size)
        grid = grid.take(index, axis=0).take(index, axis=1)
    free = grid == CellState.FREE
    unknown = grid == CellState.UNKNOWN
    np.multiply(free, np.uint8(255), out=out[CH_FREE])
    np.multiply(unknown, np.uint8(255), out=out[CH_UNKNOWN])
    np.multiply(~(free | unknown), np.uint8(255), out=out[CH_OCCUPIED])


def _frontier_xy(frontiers: Sequence[Frontier], spec: GridSpec) -> npt.NDArray[np.float64]:
    """Frontier goal points relative to the grid origin, (n, 2) m; all must lie in the grid."""
    xy = np.array([f.goal_xy for f in frontiers], dtype=np.float64).reshape(-1, 2)
    rel: npt.NDArray[np.float64] = xy - np.array([spec.origin_x, spec.origin_y])
    inside = (rel >= 0.0).all(axis=1) & (rel[:, 0] < spec.width_m) & (rel[:, 1] < spec.height_m)
    if not inside.all():
        bad = int(np.flatnonzero(~inside)[0])
        raise InvalidInput(f"frontier {bad} at {tuple(xy[bad])} m lies outside the grid")
    return rel


def _pixels(rel_xy: npt.NDArray[np.float64], side_m: float, size: int) -> IntArray:
    """Output (row, col) pixels containing points given relative to the origin, m."""
    pix = np.floor(rel_xy[:, ::-1] * (size / side_m)).astype(np.int64)
    return np.clip(pix, 0, size - 1)


def _clamped_agent(pose: Pose, spec: GridSpec) -> npt.NDArray[np.float64]:
    """Agent position relative to the origin, (1, 2) m, clamped into [0, width) x [0, height)."""
    x = min(max(pose.x - spec.origin_x, 0.0), math.nextafter(spec.width_m, 0.0))
    y = min(max(pose.y - spec.origin_y, 0.0), math.nextafter(spec.height_m, 0.0))
    return np.array([[x, y]])


def _keep_nearest(dist: npt.NDArray[np.float64], k: int) -> IntArray:
    """Indices of the ``k`` smallest distances (ties to the lower index), in input order."""
    if dist.shape[0] <= k:
        return np.arange(dist.shape[0], dtype=np.int64)
    return np.sort(np.argsort(dist, kind="stable")[:k]).astype(np.int64)


def encode(
    states: npt.ArrayLike,
    spec: GridSpec,
    frontiers: Sequence[Frontier],
    pose: Pose,
    obs_spec: ObservationSpec,
) -> Observation:
    """Encode a map, its frontiers and the agent pose for the policy.

    Args:
        states: int8 ``CellState`` codes, shape (rows, cols), any size.
        spec: The grid geometry (origin, resolution, shape).
        frontiers: Candidate frontiers; their ``goal_xy`` must lie inside the grid.
        pose: The agent pose, ENU world frame; clamped into the grid.
        obs_spec: The layout to produce.

    Returns:
        The ``Observation`` (see the module docstring for the layout).

    Raises:
        InvalidInput: ``states`` does not match ``spec``, or a frontier lies outside the grid.
    """
    grid = _check_states(states, spec)
    size, k = obs_spec.size, obs_spec.max_frontiers
    side_m = max(spec.rows, spec.cols) * spec.resolution_m
    map_u8 = np.zeros((CHANNELS, size, size), dtype=np.uint8)
    _map_channels(grid, size, map_u8)
    agent = _clamped_agent(pose, spec)
    ar, ac = _pixels(agent, side_m, size)[0]
    _stamp(map_u8[CH_AGENT], _gaussian_patch(float(obs_spec.agent_sigma_cells)), int(ar), int(ac))
    rel = _frontier_xy(frontiers, spec)
    patch = _gaussian_patch(float(obs_spec.frontier_sigma_cells))
    for row, col in _pixels(rel, side_m, size).tolist():
        _stamp(map_u8[CH_FRONTIER], patch, row, col)
    dist = np.hypot(rel[:, 0] - agent[0, 0], rel[:, 1] - agent[0, 1])
    kept = _keep_nearest(dist, k)
    n = kept.shape[0]
    features = np.zeros((k, FEATURE_DIM), dtype=np.float32)
    features[:n, 0:2] = rel[kept] / side_m
    features[:n, 2] = dist[kept] / (math.sqrt(2.0) * side_m)
    features[:n, 3:5] = agent / side_m
    index = np.full(k, -1, dtype=np.int64)
    index[:n] = kept
    for arr in (map_u8, features, index):
        arr.flags.writeable = False
    mask = index >= 0
    mask.flags.writeable = False
    return Observation(map_u8=map_u8, features=features, mask=mask, frontier_index=index)


# --- Symmetric views ----------------------------------------------------------------------
#
# The forest worlds are drawn from a distribution that the square's symmetries (the dihedral
# group D4: four rotations, four reflections) leave unchanged: poles and start are uniform in a
# square arena centred on the grid. A symmetry applied to an encoded observation gives the
# observation of the mirrored or rotated world (exactly, for a square grid whose points lie
# inside pixels rather than on their edges), whose best frontier is the same frontier. A
# policy that averages its logits over a few such views decides on what the views agree on
# rather than on one view's idiosyncrasies.

#: A D4 element as (transpose, flip_cols, flip_rows), applied in that order: ``transpose``
#: swaps x and y, ``flip_cols`` maps x to L - x, ``flip_rows`` maps y to L - y.
ViewElement = tuple[bool, bool, bool]

IDENTITY: Final[ViewElement] = (False, False, False)
ROT90: Final[ViewElement] = (True, True, False)  # (x, y) -> (L - y, x), counter-clockwise
ROT180: Final[ViewElement] = (False, True, True)
ROT270: Final[ViewElement] = (True, False, True)

#: The view sets a policy may average over, by size: each is a subgroup of D4 (identity;
#: the half turn; the four rotations; all eight symmetries).
VIEW_SETS: Final[dict[int, tuple[ViewElement, ...]]] = {
    1: (IDENTITY,),
    2: (IDENTITY, ROT180),
    4: (IDENTITY, ROT90, ROT180, ROT270),
    8: tuple((t, fc, fr) for t in (False, True) for fc in (False, True) for fr in (False, True)),
}

#: Views the flight runtime and the evaluator average over unless told otherwise: on 300
#: validation worlds two views were as good as eight at a quarter of the inference cost
#: (docs/reproduction.md, "Symmetric views").
DEFAULT_VIEWS: Final[int] = 2


def frontier_scores(
    observation: Observation, slot_scores: npt.ArrayLike, n_frontiers: int
) -> npt.NDArray[np.float64]:
    """Per-slot scores (logits) of ``observation`` back in frontier order.

    Args:
        observation: The encoding of ``n_frontiers`` frontiers.
        slot_scores: (K,) scores of its slots.
        n_frontiers: Length of the frontier list that was encoded.

    Returns:
        (n_frontiers,) float64, ``-inf`` for frontiers without a valid slot (beyond the K
        nearest, or masked).
    """
    values = np.asarray(slot_scores, dtype=np.float64)
    out = np.full(n_frontiers, -np.inf)
    valid = (observation.frontier_index >= 0) & np.asarray(observation.mask, dtype=bool)
    out[observation.frontier_index[valid]] = values[valid]
    return out


def check_views(views: int, what: str = "policy views") -> int:
    """Return ``views`` if it names a view set, else raise ConfigError naming ``what``."""
    if isinstance(views, bool) or not isinstance(views, int) or views not in VIEW_SETS:
        raise ConfigError(f"{what} must be one of {sorted(VIEW_SETS)}, got {views!r}")
    return views


def transform_arrays(
    map_u8: U8Array,
    features: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    element: ViewElement,
) -> tuple[U8Array, npt.NDArray[np.float32]]:
    """``transform`` on bare arrays: (5, S, S) map, (K, 5) features, (K,) valid rows.

    Returns new, contiguous, writeable arrays; rows that are not ``valid`` come back zero.
    """
    transpose, flip_cols, flip_rows = element
    grid = map_u8
    feats = np.array(features, dtype=np.float32)
    if transpose:
        grid = grid.transpose(0, 2, 1)
        feats = feats[:, [1, 0, 2, 4, 3]]
    if flip_cols:
        grid = grid[:, :, ::-1]
        feats[:, [0, 3]] = 1.0 - feats[:, [0, 3]]
    if flip_rows:
        grid = grid[:, ::-1, :]
        feats[:, [1, 4]] = 1.0 - feats[:, [1, 4]]
    feats[~valid] = 0.0
    return grid.copy(order="C"), feats


def transform(observation: Observation, element: ViewElement) -> Observation:
    """The observation of the world mapped by the D4 ``element`` (see ``ViewElement``).

    The map tensor's rows are y and its columns x, so the transpose swaps the two pixel axes
    and the flips reverse one. Features ``[xf, yf, d, xa, ya]`` (all over L) follow: the
    transpose swaps the x and y columns, a flip maps a coordinate c to 1 - c, and the
    distance, an isometry invariant, is kept. Padding rows stay zero; row order, the mask and
    ``frontier_index`` are unchanged, so slot i is the same frontier in every view.
    """
    map_u8, feats = transform_arrays(
        observation.map_u8, observation.features, observation.mask, element
    )
    for arr in (map_u8, feats):
        arr.flags.writeable = False
    return Observation(
        map_u8=map_u8,
        features=feats,
        mask=observation.mask,
        frontier_index=observation.frontier_index,
    )


def view_batch(
    observation: Observation, views: int
) -> tuple[U8Array, npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """The policy inputs of ``views`` symmetric views of one observation, stacked.

    Returns:
        (maps (V, 5, S, S) uint8, features (V, K, 5) float32, masks (V, K) bool); view 0 is
        the observation itself.

    Raises:
        ConfigError: ``views`` is not a key of ``VIEW_SETS``.
    """
    elements = VIEW_SETS[check_views(views)]
    obs = [observation if e == IDENTITY else transform(observation, e) for e in elements]
    return (
        np.stack([o.map_u8 for o in obs]),
        np.stack([o.features for o in obs]),
        np.stack([o.mask for o in obs]),
    )
