"""OnnxPolicySelector against hand-built ONNX graphs (no torch needed).

The reference graph scores each frontier by minus its distance feature, so the selector must
agree with the Euclidean ``nearest`` baseline on every scene: a known answer through the
real encoder, onnxruntime and the argmax.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError, InvalidInput, PolicyError, PolicySpecMismatch
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.observation import (
    ROT90,
    ROT180,
    ROT270,
    ObservationSpec,
    encode,
    transform,
)
from flightstack.exploration.selectors import (
    FrontierSelector,
    NearestSelector,
    SelectionContext,
)
from flightstack.mapping import CellState
from flightstack.policy import OnnxPolicySelector
from flightstack.policy import spec as contract
from flightstack.policy.registry import make_selector

onnx = pytest.importorskip("onnx")
helper, TensorProto = onnx.helper, onnx.TensorProto

SPEC = ObservationSpec()


def _graph(
    path: Path,
    *,
    size: int = 200,
    mask_in_graph: bool = True,
    props: dict[str, str] | None = None,
    feature: int = 2,
) -> Path:
    """logits = -frontiers[..., feature] (masked to -inf when ``mask_in_graph``); value =
    mean(map). Feature 2, the distance, makes the graph the Euclidean nearest."""
    inputs = [
        helper.make_tensor_value_info("map", TensorProto.UINT8, ["B", 5, size, size]),
        helper.make_tensor_value_info("frontiers", TensorProto.FLOAT, ["B", "M", 5]),
        helper.make_tensor_value_info("mask", TensorProto.BOOL, ["B", "M"]),
    ]
    outputs = [
        helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["B", "M"]),
        helper.make_tensor_value_info("value", TensorProto.FLOAT, ["B", 1]),
    ]
    consts = [
        helper.make_tensor("two", TensorProto.INT64, [], [feature]),
        helper.make_tensor("ninf", TensorProto.FLOAT, [], [-math.inf]),
        helper.make_tensor("axes", TensorProto.INT64, [3], [1, 2, 3]),
        helper.make_tensor("shape", TensorProto.INT64, [2], [-1, 1]),
    ]
    nodes = [
        helper.make_node("Gather", ["frontiers", "two"], ["dist"], axis=2),
        helper.make_node("Neg", ["dist"], ["score"]),
        helper.make_node("Where", ["mask", "score", "ninf"], ["logits"])
        if mask_in_graph
        else helper.make_node("Identity", ["score"], ["logits"]),
        helper.make_node("Cast", ["map"], ["mapf"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMean", ["mapf", "axes"], ["mean"], keepdims=1),
        helper.make_node("Reshape", ["mean", "shape"], ["value"]),
    ]
    model = helper.make_model(
        helper.make_graph(nodes, "nearest", inputs, outputs, initializer=consts),
        opset_imports=[helper.make_opsetid("", 18)],
    )
    model.ir_version = 8
    meta = {
        contract.META_FORMAT: contract.FORMAT_VERSION,
        contract.META_SPEC_JSON: SPEC.to_json(),
        contract.META_SPEC_FINGERPRINT: SPEC.fingerprint(),
        contract.META_NUM_TIMESTEPS: "1234",
        contract.META_GIT_REVISION: "abc123",
        contract.META_EVAL_SUMMARY: '{"mean_return": -3.5}',
        contract.META_TRAINING_CONFIG: '{"ppo": {"n_steps": 512}}',
        contract.META_VARIANT: "attention",
    }
    meta.update(props or {})
    helper.set_model_props(model, {k: v for k, v in meta.items() if v is not None})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    return _graph(tmp_path_factory.mktemp("onnx") / "nearest.onnx")


def _scene(rng: np.random.Generator, n_frontiers: int) -> SelectionContext:
    spec = GridSpec.centered(20.0, 0.1)
    states = np.full(spec.shape, CellState.UNKNOWN, dtype=np.int8)
    states[50:150, 50:150] = CellState.FREE
    frontiers = []
    for i in range(n_frontiers):
        row, col = (int(v) for v in rng.integers(0, 200, size=2))
        frontiers.append(
            Frontier((row, col), spec.center_of(row, col), spec.center_of(row, col), 5, i)
        )
    x, y = rng.uniform(-9.0, 9.0, size=2)
    return SelectionContext(
        states=states, spec=spec, frontiers=frontiers, pose=Pose(float(x), float(y)), rng=rng
    )


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 90))
def test_policy_agrees_with_nearest_on_the_distance_graph(model_path, seed, n):
    selector = OnnxPolicySelector(model_path, SPEC)
    ctx = _scene(np.random.default_rng(seed), n)
    assert selector.select(ctx) == NearestSelector().select(ctx)


def test_scores_are_minus_inf_on_padding_and_metadata_is_read(model_path):
    selector = OnnxPolicySelector(model_path, SPEC)
    ctx = _scene(np.random.default_rng(0), 5)
    obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, SPEC)
    scores = selector.scores(obs)
    assert scores.shape == (64,)
    assert scores.dtype == np.float32
    assert np.array_equal(np.isneginf(scores), ~obs.mask)
    assert np.allclose(scores[obs.mask], -obs.features[obs.mask, 2])
    meta = selector.metadata
    assert (meta.num_timesteps, meta.git_revision, meta.variant) == (1234, "abc123", "attention")
    assert meta.eval_summary == {"mean_return": -3.5}
    assert meta.training_config["ppo"]["n_steps"] == 512


@pytest.mark.parametrize("views", [1, 2, 8])
def test_padding_is_never_chosen_even_if_the_graph_forgets_the_mask(tmp_path, views):
    # Padded rows have distance 0, so an unmasked "-distance" graph scores them highest; the
    # views keep padding rows zero, so they would win in every view.
    model = _graph(tmp_path / "unmasked.onnx", mask_in_graph=False)
    selector = OnnxPolicySelector(model, SPEC, views=views)
    for seed in range(10):
        ctx = _scene(np.random.default_rng(seed), 3)
        obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, SPEC)
        assert np.isneginf(selector.scores(obs)[~obs.mask]).all()
        assert selector.select(ctx) == NearestSelector().select(ctx)


def test_mismatched_spec_is_refused_naming_both_fingerprints(model_path):
    other = ObservationSpec(max_frontiers=32)
    with pytest.raises(PolicySpecMismatch) as err:
        OnnxPolicySelector(model_path, other)
    assert SPEC.fingerprint() in str(err.value)
    assert other.fingerprint() in str(err.value)


def test_missing_file_is_a_policy_error_naming_the_path(tmp_path):
    with pytest.raises(PolicyError, match="not found") as err:
        OnnxPolicySelector(tmp_path / "absent.onnx", SPEC)
    assert "absent.onnx" in str(err.value)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_damaged_file_is_a_policy_error_with_the_cause(model_path, tmp_path, damage):
    data = model_path.read_bytes()
    bad = tmp_path / f"{damage}.onnx"
    bad.write_bytes(
        {
            "garbage": b"\x00not an onnx model\xff" * 50,
            "truncated": data[: len(data) // 2],
            "empty": b"",
        }[damage]
    )
    with pytest.raises(PolicyError) as err:
        OnnxPolicySelector(bad, SPEC)
    assert str(bad) in str(err.value)
    assert "cannot be loaded" in str(err.value)
    assert err.value.__cause__ is not None


def test_model_without_provenance_is_refused(tmp_path):
    path = _graph(tmp_path / "anon.onnx", props={contract.META_SPEC_FINGERPRINT: ""})
    with pytest.raises(PolicyError, match="fingerprint"):
        OnnxPolicySelector(path, SPEC)
    path = _graph(tmp_path / "future.onnx", props={contract.META_FORMAT: "99"})
    with pytest.raises(PolicyError, match="format"):
        OnnxPolicySelector(path, SPEC)


def test_graph_with_the_wrong_map_size_is_refused(tmp_path):
    with pytest.raises(PolicyError, match="map input"):
        OnnxPolicySelector(_graph(tmp_path / "small.onnx", size=100), SPEC)


def test_no_frontier_is_invalid_input(model_path):
    selector = OnnxPolicySelector(model_path, SPEC)
    with pytest.raises(InvalidInput):
        selector.select(_scene(np.random.default_rng(0), 0))


def test_registry_builds_the_policy_selector(model_path):
    selector = make_selector("policy", model_path=model_path)
    assert isinstance(selector, OnnxPolicySelector)
    assert isinstance(selector, FrontierSelector)
    assert selector.name == "policy"


@pytest.mark.parametrize("views", [1, 2, 4, 8])
def test_views_do_not_change_an_invariant_score(model_path, views):
    # The distance is the same in every view, so the averaged score is the distance again.
    selector = OnnxPolicySelector(model_path, SPEC, views=views)
    for seed in range(5):
        ctx = _scene(np.random.default_rng(seed), 12)
        obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, SPEC)
        assert np.allclose(selector.scores(obs)[obs.mask], -obs.features[obs.mask, 2], atol=1e-6)
        assert selector.select(ctx) == NearestSelector().select(ctx)


def test_the_score_is_the_mean_over_the_views(tmp_path):
    # logits = -xf/L: the half turn maps xf/L to 1 - xf/L, so two views must average to -0.5,
    # and four to the mean of -x, -(1 - y), -(1 - x), -y (the rotations' x features).
    path = _graph(tmp_path / "minus_x.onnx", feature=0)
    one = OnnxPolicySelector(path, SPEC, views=1)
    two = OnnxPolicySelector(path, SPEC, views=2)
    four = OnnxPolicySelector(path, SPEC, views=4)
    assert (one.views, two.views) == (1, 2)
    ctx = _scene(np.random.default_rng(11), 20)
    obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, SPEC)
    m = obs.mask
    assert np.allclose(one.scores(obs)[m], -obs.features[m, 0])
    assert np.allclose(two.scores(obs)[m], -0.5, atol=1e-6)
    expected = np.mean([one.scores(transform(obs, e))[m] for e in (ROT90, ROT180, ROT270)]
                       + [one.scores(obs)[m]], axis=0)  # fmt: skip
    assert np.allclose(four.scores(obs)[m], expected, atol=1e-6)
    assert np.isneginf(four.scores(obs)[~m]).all()


@pytest.mark.parametrize("bad", [0, 3, 5])
def test_an_unknown_view_count_is_refused(model_path, bad):
    with pytest.raises(ConfigError, match="views"):
        OnnxPolicySelector(model_path, SPEC, views=bad)


def _wall_scene() -> SelectionContext:
    """A free 20 m map cut by a wall at column 110 (rows 0-189); the robot at (100, 108).

    Frontier 0 at (100, 112) is 0.4 m away across the wall (about 18 m round it), frontier 1
    at (130, 100) 3.1 m away on the robot's side: the distance graph prefers frontier 0.
    """
    spec = GridSpec.centered(20.0, 0.1)
    states = np.full(spec.shape, CellState.FREE, dtype=np.int8)
    states[0:190, 110] = CellState.OCCUPIED
    cells = [(100, 112), (130, 100)]
    frontiers = [
        Frontier(c, spec.center_of(*c), spec.center_of(*c), 12, i) for i, c in enumerate(cells)
    ]
    x, y = spec.center_of(100, 108)
    from flightstack.planning import PlannerConfig

    return SelectionContext(
        states=states, spec=spec, frontiers=frontiers, pose=Pose(x, y),
        rng=np.random.default_rng(0), planner=PlannerConfig(robot_radius_m=0.0),
    )  # fmt: skip


def test_the_policy_defers_a_detour_in_select_and_in_the_flight_selection(model_path):
    from flightstack.exploration.selectors import DetourRule
    from flightstack.mission.selection import run_selector
    from flightstack.policy.onnx_selector import DEFAULT_DETOUR

    ctx = _wall_scene()
    plain = OnnxPolicySelector(model_path, SPEC, detour=None)
    assert plain.select(ctx) == 0  # the nearest in a straight line
    guarded = OnnxPolicySelector(model_path, SPEC)
    assert guarded.detour == DEFAULT_DETOUR
    assert guarded.select(ctx) == 1
    # the executive's selection (encode once, log the logits) decides the same way
    index, scores, note = run_selector(guarded, ctx)
    assert index == 1
    assert scores[0] > scores[1]  # the logged logits are the policy's, unchanged
    assert note.startswith("deferred 1 frontier(s) reached only by a detour")
    assert run_selector(plain, ctx)[0] == 0
    # a rule loose enough to accept the way round leaves the argmax alone
    assert OnnxPolicySelector(model_path, SPEC, detour=DetourRule(5.0, 30.0)).select(ctx) == 0
