"""Speed of one policy step of an exported model on native onnxruntime, its FLOPs (matrix ops, with
the shapes of one real run) and onnxruntime's MatMul ceiling on this machine (docs/bench.md):

    python -m facepolicy.evaluate.benchmark models/default --threads 2 --ddim-steps 2 4 8
    python -m facepolicy.evaluate.benchmark models/default --json      # one JSON object (npm run bench)
    python -m facepolicy.evaluate.benchmark models/default --write-matmul DIR   # the browser times the same MatMuls
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

# (m, k, n): a square product that is compute-bound, and the shape of the default denoiser's
# input projection (16 horizon frames, 8082 action channels -> 64; with the output projection
# 42 % of its FLOPs), which is memory-bound: 2 MB of weights for 16.6 MFLOP.
MATMUL_SHAPES = ((512, 512, 512), (16, 8082, 64))


def time_samples(fn, repeat: int, warmup: int = 2) -> list[float]:
    """Wall times (ms) of `repeat` calls after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1000)
    return samples


def summary(ms: list[float]) -> dict:
    return {"n": len(ms), "p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95)),
            "min": float(np.min(ms))}


# ---------------------------------------------------------------- FLOPs


def node_flops(op: str, attrs: dict, ins: list, outs: list) -> int:
    """Floating-point operations of one node (a multiply-add counts 2), from its input and output
    shapes (None where absent). Only matrix ops are counted; element-wise work is far smaller here."""
    if op == "MatMul":
        return 2 * int(np.prod(outs[0])) * ins[0][-1]
    if op == "Gemm":
        a = ins[0]
        k = a[0] if attrs.get("transA", 0) else a[1]
        return 2 * int(np.prod(outs[0])) * k
    if op == "Conv":
        w = ins[1]  # (C_out, C_in / group, *kernel)
        return 2 * int(np.prod(outs[0])) * int(np.prod(w[1:]))
    if op == "ConvTranspose":
        x, w = ins[0], ins[1]  # x (N, C_in, *spatial), w (C_in, C_out / group, *kernel)
        return 2 * x[0] * int(np.prod(x[1:])) * int(np.prod(w[1:]))
    if op == "Einsum":
        if len(ins) < 2:
            return 0
        sizes: dict[str, int] = {}
        for term, shape in zip(attrs["equation"].replace(" ", "").split("->")[0].split(","), ins):
            if "." in term:
                raise ValueError(f"Einsum with an ellipsis ({attrs['equation']}) is not counted")
            sizes.update(zip(term, shape))
        return 2 * int(np.prod(list(sizes.values())))
    if op == "GRU":
        x, w, r = ins[0], ins[1], ins[2]  # x (seq, batch, in) for layout 0, w (dirs, 3H, in), r (dirs, 3H, H)
        seq, batch = (x[0], x[1]) if attrs.get("layout", 0) == 0 else (x[1], x[0])
        return 2 * seq * batch * w[0] * w[1] * (w[2] + r[2])
    return 0


COUNTED_OPS = {"MatMul", "Gemm", "Conv", "ConvTranspose", "Einsum", "GRU"}


def graph_flops(path: str | Path, feeds: dict[str, np.ndarray]) -> dict:
    """FLOPs of one run of an ONNX graph on `feeds`: {"total": int, "by_op": {op: int}}.

    Shapes come from running the graph once with every intermediate value exposed as an output
    (exact, also where a Reshape's target is computed at run time, which static shape inference
    leaves unknown)."""
    import onnx
    import onnxruntime as ort

    model = onnx.load(str(path))
    g = model.graph
    initializers = {i.name: list(i.dims) for i in g.initializer}
    missing = [i.name for i in g.input if i.name not in feeds and i.name not in initializers]
    if missing:
        raise ValueError(f"{path}: no value for its input {', '.join(missing)}")
    known = {o.name for o in g.output}
    wanted = [v for n in g.node if n.op_type in COUNTED_OPS for v in list(n.input) + list(n.output)]
    for name in dict.fromkeys(wanted):
        if name and name not in known and name not in initializers and name not in feeds:
            g.output.append(onnx.ValueInfoProto(name=name))
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    shapes = {n: list(v.shape) for n, v in zip(names, sess.run(None, feeds))}
    shapes.update(initializers)
    shapes.update({k: list(v.shape) for k, v in feeds.items()})
    by_op: dict[str, int] = {}
    for n in g.node:
        if n.op_type not in COUNTED_OPS:
            continue
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in n.attribute}
        attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in attrs.items()}
        f = node_flops(n.op_type, attrs, [shapes.get(i) if i else None for i in n.input],
                       [shapes.get(o) for o in n.output])
        by_op[n.op_type] = by_op.get(n.op_type, 0) + int(f)
    return {"total": sum(by_op.values()), "by_op": by_op}


def step_flops(folder: Path, files: dict[str, str], feeds: dict[str, dict], steps: list[int]) -> dict:
    """FLOPs per graph call (each graph g of `files` run on feeds[g]) and per policy step
    (audio encoder + perception + K denoiser calls)."""
    per_graph = {g: graph_flops(folder / files[g], feeds[g]) for g in files}
    fixed = per_graph["audio_encoder"]["total"] + per_graph["perception"]["total"]
    return {"per_graph": per_graph,
            "per_step": {str(k): fixed + k * per_graph["denoiser"]["total"] for k in steps}}


# ---------------------------------------------------------------- MatMul ceiling


def matmul_graph(m: int, k: int, n: int):
    """One MatMul (m, k) x (k, n) -> (m, n), the weight an initializer, as a model reads it."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    w = np.random.default_rng(0).standard_normal((k, n)).astype(np.float32) * 0.01
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["a", "w"], ["y"])], f"matmul_{m}x{k}x{n}",
        [helper.make_tensor_value_info("a", TensorProto.FLOAT, [m, k])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [m, n])],
        [numpy_helper.from_array(w, "w")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8  # what onnxruntime-web reads
    onnx.checker.check_model(model)
    return model


def matmul_gflops(m: int, k: int, n: int, threads: int, repeat: int = 30) -> dict:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(matmul_graph(m, k, n).SerializeToString(), opts, providers=["CPUExecutionProvider"])
    a = np.random.default_rng(1).standard_normal((m, k)).astype(np.float32)
    ms = summary(time_samples(lambda: sess.run(None, {"a": a}), repeat, warmup=3))
    return {"m": m, "k": k, "n": n, "threads": threads, "ms_p50": ms["p50"], "gflops": 2 * m * k * n / ms["p50"] / 1e6}


# ---------------------------------------------------------------- main


def measure(model: str, threads: int, steps: list[int], repeat: int) -> dict:
    """Everything `--json` prints: per-graph and per-step wall times, FLOPs, the MatMul ceiling."""
    import onnxruntime as ort

    from ..contract.runtimes import OnnxRuntime
    from ..contract.stream import PolicyStream

    rt = OnnxRuntime(model, threads=threads)
    cfg = rt.contract
    rng = np.random.default_rng(0)
    window = (rng.standard_normal(cfg.audio_window) * 0.1).astype(np.float32)
    feats = rt.encode_audio(window)
    states = np.repeat(rt.template[None], cfg.n_obs, 0)
    obs = rt.observe(states, feats)
    noisy = rng.standard_normal((cfg.horizon, cfg.action_channels)).astype(np.float32)
    parts = {
        "audio_encoder": summary(time_samples(lambda: rt.encode_audio(window), repeat)),
        "perception": summary(time_samples(lambda: rt.observe(states, feats), repeat)),
        "denoiser_call": summary(time_samples(lambda: rt.predict_noise(noisy, cfg.train_timesteps - 1, obs), repeat)),
    }
    audio = (rng.standard_normal(cfg.sample_rate * 30) * 0.1).astype(np.float32)
    step_seconds = cfg.n_act / cfg.fps
    per_k = []
    for k in steps:
        loop = PolicyStream(rt, ddim_steps=k)
        s = summary(time_samples(lambda: loop.step(audio), repeat))
        per_k.append({"k": k, **s, "rtf": step_seconds / (s["p50"] / 1000)})
    feeds = {"audio_encoder": {"audio": window[None]}, "perception": {"states": states[None], "audio_features": feats[None]},
             "denoiser": {"noisy_actions": noisy[None], "timestep": np.array([cfg.train_timesteps - 1], np.int64),
                          "observation": obs[None]}}
    flops = step_flops(Path(model), {g: rt.manifest["graphs"][g]["file"] for g in feeds}, feeds, steps)
    return {
        "runtime": f"onnxruntime {ort.__version__} (Python, CPUExecutionProvider)",
        "threads": threads, "repeat": repeat, "step_seconds": step_seconds,
        "cpu": platform.processor() or platform.machine(),
        "parts": parts, "steps": per_k, "flops": flops,
        "matmul": [matmul_gflops(m, k, n, threads) for m, k, n in MATMUL_SHAPES],
    }


def print_tables(r: dict) -> None:
    print(f"{r['runtime']}, {r['threads']} threads, {r['repeat']} calls each")
    print("| part | p50 ms | p95 ms |\n|---|---|---|")
    for name, s in r["parts"].items():
        print(f"| {name} | {s['p50']:.2f} | {s['p95']:.2f} |")
    print("\n| DDIM steps K | policy step p50 ms | p95 ms | real-time factor | GFLOP per step | GFLOP/s |\n|---|---|---|---|---|---|")
    for s in r["steps"]:
        gf = r["flops"]["per_step"][str(s["k"])] / 1e9
        print(f"| {s['k']} | {s['p50']:.2f} | {s['p95']:.2f} | {s['rtf']:.1f} | {gf:.3f} | {gf / (s['p50'] / 1000):.1f} |")
    print("\n| MatMul m x k x n | ms | GFLOP/s |\n|---|---|---|")
    for mm in r["matmul"]:
        print(f"| {mm['m']} x {mm['k']} x {mm['n']} | {mm['ms_p50']:.3f} | {mm['gflops']:.1f} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--ddim-steps", type=int, nargs="+", default=[2, 4, 8], metavar="K",
                   help="DDIM step counts to time a policy step at (default: 2 4 8)")
    p.add_argument("--repeat", type=int, default=30)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--write-matmul", metavar="DIR", help="write the MatMul graphs (matmul-MxKxN.onnx) to DIR and exit")
    a = p.parse_args(argv)
    if a.write_matmul:
        out = Path(a.write_matmul)
        out.mkdir(parents=True, exist_ok=True)
        for m, k, n in MATMUL_SHAPES:
            (out / f"matmul-{m}x{k}x{n}.onnx").write_bytes(matmul_graph(m, k, n).SerializeToString())
        return 0
    r = measure(a.model, a.threads, a.ddim_steps, a.repeat)
    if a.json:
        print(json.dumps(r))
    else:
        print_tables(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
