"""Weight averaging of a run's snapshots (``python -m training.average``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from flightstack.core.errors import ConfigError
from training.average import average_states, main

pytestmark = pytest.mark.training


def _snapshot(path: Path, value: float, steps: int, counter: int = 3) -> Path:
    shared = torch.full((2, 2), value, dtype=torch.float16)
    state = {"a.weight": shared, "b.weight": shared, "bias": torch.tensor([value, -value]).half()}
    state["count"] = torch.tensor(counter)
    torch.save(state, path)
    path.with_suffix(".json").write_text(json.dumps({"num_timesteps": steps}))
    return path


def test_the_mean_keeps_dtype_aliases_and_integer_buffers(tmp_path: Path) -> None:
    states = [
        torch.load(_snapshot(tmp_path / f"s{k}.pt", v, 10 * k), weights_only=True)
        for k, v in enumerate([1.0, 2.0, 6.0])
    ]
    mean = average_states(states)
    assert torch.equal(mean["a.weight"], torch.full((2, 2), 3.0, dtype=torch.float16))
    assert mean["a.weight"] is mean["b.weight"]  # one storage in, one storage out
    assert mean["bias"].tolist() == [3.0, -3.0]
    assert mean["count"].item() == 3


def test_the_cli_writes_weights_and_a_sidecar_with_the_newest_step(tmp_path: Path) -> None:
    a = _snapshot(tmp_path / "eval_1.pt", 1.0, 100)
    b = _snapshot(tmp_path / "eval_2.pt", 3.0, 200)
    out = tmp_path / "avg.pt"
    lines: list[str] = []
    assert main([str(a), str(b), "--out", str(out)], lines.append) == 0
    assert torch.load(out, weights_only=True)["bias"].tolist() == [2.0, -2.0]
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["num_timesteps"] == 200
    assert [x["num_timesteps"] for x in sidecar["averaged"]] == [100, 200]
    assert "2 snapshots" in lines[-1]


def test_mismatches_are_refused_by_name(tmp_path: Path) -> None:
    a = _snapshot(tmp_path / "a.pt", 1.0, 1)
    b = _snapshot(tmp_path / "b.pt", 2.0, 2, counter=4)
    with pytest.raises(ConfigError, match="count"):
        average_states([torch.load(p, weights_only=True) for p in (a, b)])
    with pytest.raises(ConfigError, match="at least two"):
        average_states([torch.load(a, weights_only=True)])
    other = {"a.weight": torch.zeros(3, 2).half()}
    with pytest.raises(ConfigError, match="names"):
        average_states([torch.load(a, weights_only=True), other])
    lines: list[str] = []
    assert main([str(a), str(a), "--out", str(tmp_path / "x.pt")], lines.append) == 1
    assert "twice" in lines[-1]
    (tmp_path / "junk.pt").write_bytes(b"junk")
    (tmp_path / "junk.json").write_text(json.dumps({"num_timesteps": 5}))
    assert (
        main([str(a), str(tmp_path / "junk.pt"), "--out", str(tmp_path / "x.pt")], lines.append)
        == 1
    )
    assert "junk.pt" in lines[-1]
    assert not (tmp_path / "x.pt").exists()
