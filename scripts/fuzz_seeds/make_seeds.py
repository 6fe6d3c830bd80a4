"""Rebuild the fuzz seeds: a tiny frontier-policy ONNX model and a small flight log.

    python scripts/fuzz_seeds/make_seeds.py [--log runs/SOME_RUN/flight.mcap]

``tiny_policy.onnx`` has the shipped model's inputs, outputs and metadata but a two-node graph
(logits = the sum of each frontier's features), so the loader's every check passes on it and a
mutation of its 1 kB costs the fuzzer microseconds, not the 16 MB of the real model.
``small_flight.mcap`` holds the first ``/config``, ``/decision`` and a few ``/pose`` messages
of a real SITL flight log, written with mcap's own writer (chunked, with a summary and
indexes, as the recorder writes them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent


def make_model(out: Path) -> None:
    """Write the tiny policy model."""
    import onnx
    from onnx import TensorProto, helper

    shipped = onnx.load(str(ROOT / "models" / "frontier_policy.onnx"), load_external_data=False)
    inputs = [
        helper.make_tensor_value_info("map", TensorProto.UINT8, ["batch", 5, 200, 200]),
        helper.make_tensor_value_info("frontiers", TensorProto.FLOAT, ["batch", "frontiers", 5]),
        helper.make_tensor_value_info("mask", TensorProto.BOOL, ["batch", "frontiers"]),
    ]
    outputs = [
        helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", "frontiers"]),
        helper.make_tensor_value_info("value", TensorProto.FLOAT, ["batch", 1]),
    ]
    axes2 = helper.make_tensor("axes2", TensorProto.INT64, [1], [2])
    axes1 = helper.make_tensor("axes1", TensorProto.INT64, [1], [1])
    nodes = [
        helper.make_node("ReduceSum", ["frontiers", "axes2"], ["logits"], keepdims=0),
        helper.make_node("ReduceSum", ["logits", "axes1"], ["value"], keepdims=1),
    ]
    graph = helper.make_graph(nodes, "tiny_policy", inputs, outputs, [axes2, axes1])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 10
    keep = ("frontier_policy_format", "obs_spec_json", "obs_spec_fingerprint", "policy_variant")
    for prop in shipped.metadata_props:
        if prop.key in keep:
            model.metadata_props.add(key=prop.key, value=prop.value)
    onnx.checker.check_model(model)
    out.write_bytes(model.SerializeToString())


def make_log(src: Path, out: Path, poses: int = 3) -> None:
    """Copy the first /config, /decision and ``poses`` /pose messages of ``src``."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    wanted = {"/config": 1, "/decision": 1, "/pose": poses}
    with src.open("rb") as f, out.open("wb") as g:
        # Uncompressed chunks, so that byte edits reach the JSON and not only the zstd frame.
        writer = Writer(g, chunk_size=1024, compression=CompressionType.NONE)
        writer.start()
        channels: dict[str, int] = {}
        for schema, channel, message in make_reader(f).iter_messages(topics=list(wanted)):
            if wanted[channel.topic] <= 0:
                continue
            wanted[channel.topic] -= 1
            if channel.topic not in channels:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.topic] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid
                )
            writer.add_message(
                channels[channel.topic], message.log_time, message.data, message.publish_time
            )
            if not any(wanted.values()):
                break
        writer.finish()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--log", type=Path, help="a SITL flight.mcap to take the log seed from")
    args = p.parse_args()
    make_model(HERE / "tiny_policy.onnx")
    if args.log:
        make_log(args.log, HERE / "small_flight.mcap")
