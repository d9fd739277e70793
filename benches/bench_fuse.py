"""Side-by-side benchmark of the whole fusion pipeline, in one process.

    python benches/bench_fuse.py [--frames 3000] [--batch 1024]

Times, for K=3 cameras and J=32 joints with the BP network 384→128→128→128→96 (f32, one thread):

* ``Fuser.fuse()`` (one frame) and ``Fuser.fuse_batch()`` (1024 frames): transform → normalise →
  MLP → denormalise, from Python;
* the same pipeline written in NumPy (vectorised: bone vectors at once, the tree as a path matrix);
* onnxruntime running the MLP alone (one intra-op thread);
* the same network as a residual model, over each output offset the trainer writes (the
  ``robust`` fusion of the world views, normalised — the default —, their confidence-level mean,
  the same mean of the normalised views, and the ``robust`` fusion of the normalised views): what
  the offset costs;
* the hand-made fusers ``mean``, ``confidence`` and ``robust`` through the same pipeline;
* the FLOP bound: multiply-adds of the MLP ÷ this CPU's single-thread f32 matmul rate on the
  network's own layer shapes at batch 1024 (384→128, 128→128 twice, 128→96), measured here with
  NumPy's BLAS. The 1024-frame batch and the bound are timed in alternating blocks, each keeping its
  best, and the ratio of every block is printed too: the spread says how busy the machine was.

It prints the CPU, the SIMD path the kernels run (``SKELFUSE_SIMD``, ``skelfuse info --cpu``),
µs/frame, the ratios, and the speed goals of the CPU issue (#20) with the ratio each reached;
absolute times on a shared machine drift, ratios much less. Nothing here is asserted: this is a
measurement, not a test.
"""

from __future__ import annotations

import argparse
import itertools
import os
import time

import numpy as np

import skelfuse as sf

K, J = 3, 32
HIDDEN = (128, 128, 128)
# Alternating blocks of the batch timing against the FLOP bound.
BLOCKS = 5


def random_model(rng, rig):
    n, m = K * J * 4, J * 3
    sizes = [n, *HIDDEN, m]
    weights = [(rng.normal(size=(b, a)) / np.sqrt(a)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:])]
    biases = [rng.normal(scale=0.1, size=b).astype(np.float32) for b in sizes[1:]]
    std = dict(
        input_mean=np.zeros(n, np.float32), input_std=np.full(n, 200.0, np.float32),
        output_mean=np.zeros(m, np.float32), output_std=np.full(m, 200.0, np.float32),
    )
    return sf.FusionModel.from_arrays(weights, biases, camera_ids=rig.camera_ids, **std), weights, biases, std


def residual_models(rig, weights, biases, std):
    """The same network as residual models: (name, model) over each output offset the trainer writes
    (the level means with the trainer's default 5 mm limit on the corrections); "world robust" is
    the trainer's default model, fed in the body frame, and beside it the same fed in the world's."""
    offsets = {
        "world robust": dict(output_offset="world_robust_v1", offset_level_weights=[0.0, 0.25, 0.6, 1.0], max_correction_mm=5.0, input_frame="body_v1"),
        "world robust, world frame": dict(output_offset="world_robust_v1", offset_level_weights=[0.0, 0.25, 0.6, 1.0], max_correction_mm=5.0),
        "world level mean": dict(output_offset="world_level_mean_v1", offset_level_weights=[0.0, 0.05, 1.0, 1.0], max_correction_mm=5.0),
        "level mean": dict(output_offset="views_level_mean_v1", offset_level_weights=[0.0, 0.05, 1.0, 1.0], max_correction_mm=5.0),
        "robust": dict(output_offset="views_robust_v1", offset_level_weights=[0.0, 0.25, 0.6, 1.0]),
    }
    return [(name, sf.FusionModel.from_arrays(weights, biases, camera_ids=rig.camera_ids, **std, **o)) for name, o in offsets.items()]


class NumpyPipeline:
    """The same pipeline in NumPy, written as a careful NumPy user would (no Python loop per joint)."""

    def __init__(self, rig, weights, biases, std, topology=sf.K4ABT_32):
        self.r = rig.world_from_camera[:, :3, :3].astype(np.float32)
        self.t = rig.world_from_camera[:, :3, 3].astype(np.float32)
        self.parents = topology.parents
        self.children = topology.bones[:, 1]
        self.bone_parents = topology.bones[:, 0]
        # path[j, b] = 1 when bone b lies on the path root → j: N = path @ bone_vectors.
        path = np.zeros((J, len(self.children)), np.float32)
        for b, c in enumerate(self.children):
            path[c] = path[self.parents[c]]
            path[c, b] = 1.0
        self.path = path
        self.reference = topology.reference_bone_lengths_mm[self.children][:, None]
        # Standardisation folded into the first and last layers, as the Rust loader does.
        w = [x.astype(np.float32) for x in weights]
        b = [x.astype(np.float32) for x in biases]
        w0 = w[0] / std["input_std"]
        b[0] = b[0] - w0 @ std["input_mean"]
        w[0] = w0
        w[-1] = w[-1] * std["output_std"][:, None]
        b[-1] = b[-1] * std["output_std"] + std["output_mean"]
        self.wt = [x.T.copy() for x in w]
        self.b = b
        self.level_weights = np.array([0.0, 0.25, 0.6, 1.0], np.float32)

    def __call__(self, positions, confidence, bone_lengths):
        """positions float32[B,K,J,3], confidence uint8[B,K,J] -> float32[B,J,3] world."""
        world = np.einsum("kij,bknj->bkni", self.r, positions) + self.t[None, :, None, :]
        d = world[:, :, self.children] - world[:, :, self.bone_parents]
        unit = d / np.linalg.norm(d, axis=-1, keepdims=True)
        normalized = np.einsum("jb,skbx->skjx", self.path, unit * self.reference)
        x = np.concatenate([normalized, confidence[..., None].astype(np.float32)], axis=-1).reshape(len(positions), -1)
        h = x
        for i, (wt, b) in enumerate(zip(self.wt, self.b)):
            h = h @ wt + b
            if i < len(self.wt) - 1:
                h = 1.0 / (1.0 + np.exp(-h))
        fused = h.reshape(-1, J, 3)
        fd = fused[:, self.children] - fused[:, self.bone_parents]
        # Rebuilt with this frame's bones: the mean over the views that observe both ends (MEDIUM
        # or better), the running estimate elsewhere (the core's `observed_view_lengths_into`).
        observed = (confidence[:, :, self.children] >= 2) & (confidence[:, :, self.bone_parents] >= 2)
        views = observed.sum(axis=1)
        seen_mm = (np.linalg.norm(d, axis=-1) * observed).sum(axis=1)
        frame_mm = np.where(views > 0, seen_mm / np.maximum(views, 1), bone_lengths[self.children][None, :])
        fu = fd / np.linalg.norm(fd, axis=-1, keepdims=True) * frame_mm[..., None]
        w = self.level_weights[confidence[:, :, 0]]
        root = (w[..., None] * world[:, :, 0]).sum(1) / w.sum(1)[:, None]
        return np.einsum("jb,sbx->sjx", self.path, fu) + root[:, None, :]


def onnx_session(weights, biases):
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits, prev = [], [], "x"
    for i, (w, b) in enumerate(zip(weights, biases)):
        inits += [numpy_helper.from_array(w, f"w{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("Gemm", [prev, f"w{i}", f"b{i}"], [f"g{i}"], transB=1))
        prev = f"g{i}"
        if i < len(weights) - 1:
            nodes.append(helper.make_node("Sigmoid", [prev], [f"s{i}"]))
            prev = f"s{i}"
    graph = helper.make_graph(
        nodes, "mlp", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, weights[0].shape[1]])],
        [helper.make_tensor_value_info(prev, TensorProto.FLOAT, [None, weights[-1].shape[0]])], inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def p50_us(fn, repeats):
    for _ in range(min(200, repeats)):
        fn()
    ticks = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        ticks[i] = time.perf_counter_ns() - t0
    return float(np.median(ticks) / 1e3), float(np.quantile(ticks, 0.99) / 1e3)


def best_us(fn, repeats=25):
    fn()
    return min(_timed(fn) for _ in range(repeats))


def _timed(fn):
    t0 = time.perf_counter_ns()
    fn()
    return (time.perf_counter_ns() - t0) / 1e3


def matmul_rate_macs_per_s(operands):
    """Single-thread f32 GEMM rate of this CPU on ``operands`` (NumPy's BLAS): their multiply-adds
    over the sum of each product's best time."""
    us = sum(best_us(lambda a=a, b=b: a @ b, repeats=15) for a, b in operands)
    return sum(a.shape[0] * a.shape[1] * b.shape[1] for a, b in operands) / (us * 1e-6)


def gemm_operands(batch=1024):
    """The network's own layer products at ``batch`` frames: input [batch, n] times Wᵀ [n, m] for
    each layer 384→128, 128→128, 128→128, 128→96."""
    rng = np.random.default_rng(0)
    sizes = [K * J * 4, *HIDDEN, J * 3]
    return [(rng.normal(size=(batch, n)).astype(np.float32), rng.normal(size=(n, m)).astype(np.float32))
            for n, m in zip(sizes[:-1], sizes[1:])]


def batch_against_bound(batch_fn, frames, macs, blocks=BLOCKS):
    """µs/frame of ``batch_fn`` and the FLOP bound, timed in alternating blocks (ours best of 25,
    then the bound's matmuls best of 15): both see the same spells of a busy neighbour, and each keeps
    its best over all blocks. A block runs its contender back to back, so neither evicts the other's
    data between the runs that count. Returns (ours, bound, per-block ratios)."""
    operands = gemm_operands()
    ours, rate, ratios = float("inf"), 0.0, []
    for _ in range(blocks):
        block_ours = best_us(batch_fn) / frames
        block_rate = matmul_rate_macs_per_s(operands)
        ours, rate = min(ours, block_ours), max(rate, block_rate)
        ratios.append(block_ours / (macs / block_rate * 1e6))
    return ours, macs / rate * 1e6, ratios


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=3000, help="single-frame calls timed (default 3000)")
    ap.add_argument("--batch", type=int, default=1024, help="batch size (default 1024)")
    args = ap.parse_args()

    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:  # pragma: no cover
        raise SystemExit("pip install '.[bench]' first (threadpoolctl, onnxruntime, onnx)") from None
    threadpool_limits(1)  # for the whole run: nothing restores it
    blas = ", ".join(f"{i['internal_api']} {i.get('architecture', '')}".strip() for i in threadpool_info())

    session = sf.sim.simulate(rig="paper3", motion=["walk", "reach", "hands_behind_back"], seconds=max(40.0, args.batch / 30 + 1), fps=30, seed=0)
    rig = session.rig
    # The simulator's truth seen by each camera with 10 mm noise, the simulator's levels with NONE
    # raised to LOW: the NumPy pipeline has no NONE handling, and both must do the same work.
    camera_from_world = rig.camera_from_world()
    pos = np.stack([sf.transform_points(m, session.truth) for m in camera_from_world], axis=1)
    pos += np.random.default_rng(1).normal(scale=10.0, size=pos.shape).astype(np.float32)
    conf = np.maximum(session.confidence, 1)
    rng = np.random.default_rng(0)
    model, weights, biases, std = random_model(rng, rig)
    fuser = sf.Fuser(rig, model)
    fuser.fuse_batch(pos, conf)  # settle the bone lengths
    lengths = fuser.bone_lengths_mm
    npipe = NumpyPipeline(rig, weights, biases, std)
    B = min(args.batch, len(pos))

    # The NumPy pipeline has no memory across frames and no hand prior: the agreement is checked
    # without them (the timings below are of the default fuser, both on).
    plain = sf.Fuser(rig, model, memory=False, hand_prior=False)
    plain.fuse_batch(pos, conf)
    ours_batch = plain.fuse_batch(pos[:B], conf[:B])
    np_batch = npipe(pos[:B], conf[:B], lengths)
    agree = float(np.nanmax(np.abs(ours_batch - np_batch)))

    # One (positions, confidence) pair of views per frame, made up front: the timed call is fuse()
    # itself, on matching frames (not NumPy's indexing, ~0.2 µs a call, nor one frame's positions
    # with the next frame's levels).
    frames = itertools.cycle(list(zip(pos, conf)))
    ours1 = p50_us(lambda: fuser.fuse(*next(frames)), args.frames)
    np1 = p50_us(lambda: npipe(pos[:1], conf[:1], lengths), args.frames)
    oursB, bound_us, block_ratios = batch_against_bound(lambda: fuser.fuse_batch(pos[:B], conf[:B]), B, model.multiply_adds)
    npB = best_us(lambda: npipe(pos[:B], conf[:B], lengths)) / B
    features = fuser.features(pos[:B], conf[:B])
    mlpB = best_us(lambda: model.forward(features)) / B
    mlp1 = p50_us(lambda: model.forward(features[:1]), args.frames)

    try:
        # The same network as ours: standardisation folded into the first and last layers.
        ort_sess = onnx_session([wt.T.copy() for wt in npipe.wt], npipe.b)
        x1, xB = features[:1], features[:B]
        ort1 = p50_us(lambda: ort_sess.run(None, {"x": x1}), args.frames)
        ortB = best_us(lambda: ort_sess.run(None, {"x": xB})) / B
    except ImportError:
        ort1, ortB = (float("nan"), float("nan")), float("nan")

    # What a residual model's offset adds (the trainer's default is the world robust fusion).
    residual = []
    for name, m in residual_models(rig, weights, biases, std):
        f = sf.Fuser(rig, m)
        f.fuse_batch(pos, conf)
        residual.append((name, p50_us(lambda: f.fuse(*next(frames)), args.frames), best_us(lambda: f.fuse_batch(pos[:B], conf[:B])) / B))

    # The hand-made fusers through the same pipeline (world views fused, then normalised).
    hand = []
    for name in ("mean", "confidence", "robust"):
        f = sf.Fuser(rig, name)
        f.fuse_batch(pos, conf)
        hand.append((name, p50_us(lambda: f.fuse(*next(frames)), args.frames), best_us(lambda: f.fuse_batch(pos[:B], conf[:B])) / B))

    macs = model.multiply_adds
    rate = macs / (bound_us * 1e-6)

    cpu = sf.cpu_features()
    print(f"CPU: {cpu['cpu']} ({cpu['arch']}); SIMD paths it runs: {', '.join(cpu['supported'])}; "
          f"kernels on: {cpu['path']}" + (f" (SKELFUSE_SIMD={cpu['requested']})" if cpu["requested"] else " (the best it has)"))
    print(f"skelfuse fusion benchmark: K={K}, J={J}, MLP {model.num_inputs}→{'→'.join(map(str, model.hidden))}→{model.num_outputs} "
          f"({macs} multiply-adds), f32, 1 thread; BLAS: {blas}; cpu count {os.cpu_count()}")
    print(f"single-thread f32 matmul rate on the network's layer shapes at batch 1024 (NumPy BLAS): {rate / 1e9:.1f} GMAC/s "
          f"→ FLOP bound {bound_us:.2f} µs/frame")
    print(f"skelfuse vs NumPy pipeline, max |difference| over {B} frames: {agree:.3f} mm")
    print()
    print("| what | batch 1: p50 µs (p99) | batch %d: µs/frame |" % B)
    print("|---|---:|---:|")
    print(f"| skelfuse fuse() whole pipeline | {ours1[0]:.2f} ({ours1[1]:.1f}) | {oursB:.3f} |")
    print(f"| NumPy, same pipeline | {np1[0]:.2f} ({np1[1]:.1f}) | {npB:.3f} |")
    print(f"| skelfuse MLP alone (FusionModel.forward) | {mlp1[0]:.2f} ({mlp1[1]:.1f}) | {mlpB:.3f} |")
    print(f"| onnxruntime, MLP alone | {ort1[0]:.2f} ({ort1[1]:.1f}) | {ortB:.3f} |")
    for name, one, batch in residual:
        print(f"| skelfuse fuse(), residual model, {name} offset | {one[0]:.2f} ({one[1]:.1f}) | {batch:.3f} |")
    for name, one, batch in hand:
        print(f"| skelfuse fuse(), hand-made `{name}` | {one[0]:.2f} ({one[1]:.1f}) | {batch:.3f} |")
    print(f"| FLOP bound (MLP) | {bound_us:.2f} | {bound_us:.3f} |")
    print()
    print(f"ratios: NumPy/skelfuse batch 1 = {np1[0] / ours1[0]:.1f}x, batch {B} = {npB / oursB:.1f}x; "
          f"onnxruntime MLP / skelfuse whole pipeline batch 1 = {ort1[0] / ours1[0]:.2f}x; "
          f"skelfuse batch {B} / FLOP bound = {oursB / bound_us:.2f}x (MLP alone {mlpB / bound_us:.2f}x)")
    print(f"batch {B} / FLOP bound in each of {len(block_ratios)} alternating blocks: "
          + ", ".join(f"{r:.2f}" for r in block_ratios) + " (the ratio above: best of all blocks each)")
    default = dict((name, (one, batch)) for name, one, batch in residual)["world robust"]
    robust = dict((name, (one, batch)) for name, one, batch in hand)["robust"]
    goals = [
        ("default model fuse() p50 / FLOP bound", default[0][0] / bound_us, "≤", 2.0),
        ("NumPy pipeline (direct network) / default model fuse() p50", np1[0] / default[0][0], "≥", 12.0),
        ("NumPy pipeline / direct model fuse() p50", np1[0] / ours1[0], "≥", 12.0),
        ("robust fuse() p50 / FLOP bound", robust[0][0] / bound_us, "≤", 1.0),
        (f"batch {B}, direct network, whole pipeline / FLOP bound", oursB / bound_us, "≤", 1.4),
        (f"batch {B}, default model / FLOP bound", default[1] / bound_us, "≤", 1.8),
    ]
    print()
    print(f"speed goals (#20) on {cpu['cpu']}, SIMD path {cpu['path']}:")
    for what, ratio, op, goal in goals:
        met = ratio <= goal if op == "≤" else ratio >= goal
        print(f"  {what}: {ratio:.2f}x (goal {op} {goal}x) {'met' if met else 'NOT met'}")


if __name__ == "__main__":
    main()
