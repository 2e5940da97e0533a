"""ONNX export of policy files: the whole deterministic policy in one graph, raw
observations ``obs`` ``(n, obs_dim)`` float64 in, actions ``action`` ``(n, action_dim)``
float32 out, in the control range — the normalisation in float64 as the library does it,
the network in float32.

Needs the ``onnx`` package (``pip install 'contrairl[onnx]'``); ``onnxruntime`` runs it.
"""

from __future__ import annotations

import os

import numpy as np

OPSET = 17


def export_policy(policy, path: str | os.PathLike) -> str:
    """Writes ``policy`` (a :class:`contrairl.Policy`) as an ONNX model at ``path``."""
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError(
            "ONNX export needs the onnx package: pip install onnx (or 'contrairl[onnx]')"
        ) from e

    p = policy._native.parameters()
    nodes, inits = [], []

    def const(name, value):
        inits.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def node(op, inputs, output, **attrs):
        nodes.append(helper.make_node(op, inputs, [output], **attrs))
        return output

    if p["kind"] == "sac":
        x = "obs"
        if p["normalize_obs"]:
            std = np.sqrt(p["obs_var"] + 1e-8)
            x = node("Sub", [x, const("obs_mean", p["obs_mean"])], "centred")
            x = node("Div", [x, const("obs_std", std)], "scaled")
            clip = float(p["obs_clip"])
            x = node("Clip", [x, const("clip_low", np.float64(-clip)), const("clip_high", np.float64(clip))], "normalised")
        x = node("Cast", [x], "x0", to=TensorProto.FLOAT)
        layers = p["layers"]
        for i, (w, b) in enumerate(layers):
            y = node("Gemm", [x, const(f"w{i}", w), const(f"b{i}", b)], f"z{i}", transB=1)
            x = y if i == len(layers) - 1 else node("Relu", [y], f"h{i}")
        a = policy.action_dim
        mean = node(
            "Slice",
            [x, const("head_start", np.array([0], np.int64)), const("head_end", np.array([a], np.int64)), const("head_axis", np.array([1], np.int64))],
            "mean",
        )
        squashed = node("Tanh", [mean], "squashed")
        low = p["ctrl_low"].astype(np.float32)
        half_span = (0.5 * (p["ctrl_high"] - p["ctrl_low"])).astype(np.float32)
        # low + 0.5 (v + 1)(high - low), as the library rescales
        shifted = node("Add", [squashed, const("one", np.float32(1.0))], "shifted")
        spread = node("Mul", [shifted, const("half_span", half_span)], "spread")
        node("Add", [spread, const("ctrl_low", low)], "action")
    elif p["kind"] == "linear":
        x = node("Sub", ["obs", const("obs_mean", p["obs_mean"])], "centred")
        x = node("Div", [x, const("obs_std", p["obs_std"])], "normalised")
        x = node("MatMul", [x, const("weights_t", np.ascontiguousarray(p["weights"].T))], "linear")
        x = node("Clip", [x, const("clip_low", np.float64(-1.0)), const("clip_high", np.float64(1.0))], "clipped")
        node("Cast", [x], "action", to=TensorProto.FLOAT)
    else:  # pragma: no cover - the native side knows two kinds
        raise ValueError(f"no ONNX export for a {p['kind']} policy")

    graph = helper.make_graph(
        nodes,
        f"contrairl-{policy.env}-{p['kind']}-policy",
        [helper.make_tensor_value_info("obs", TensorProto.DOUBLE, ["n", policy.obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["n", policy.action_dim])],
        inits,
    )
    model = helper.make_model(
        graph,
        producer_name="contrairl",
        opset_imports=[helper.make_opsetid("", OPSET)],
    )
    model.doc_string = f"{policy!r}: raw observations (float64) -> actions in the control range"
    onnx.checker.check_model(model)
    path = os.fspath(path)
    onnx.save(model, path)
    return path
