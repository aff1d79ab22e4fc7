"""`facepolicy train`: train a 3DFacePolicy model, in one readable script.

    facepolicy train --data data/corpus-default --out runs/default --minutes 50
    torchrun --nproc_per_node 2 -m facepolicy.cli train ...   (DistributedDataParallel: NCCL on GPUs, gloo on CPU)

AdamW with cosine decay after a short warmup, EMA weights (exported), resumable checkpoints
(<out>/last.pt), metrics.jsonl and loss.png. A non-finite loss stops the run, keeping the last good
checkpoint."""
from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from pathlib import Path

from .config import TrainConfig, add_arguments, from_args  # noqa: F401  (add_arguments: the CLI's)


class NonFiniteLoss(RuntimeError):
    pass


def lr_at(step: int, progress: float, lr: float, lr_min: float, warmup: int) -> float:
    """Linear warmup over `warmup` steps, then cosine from lr to lr_min as progress goes 0 -> 1."""
    if step < warmup:
        return lr * (step + 1) / warmup
    return lr_min + 0.5 * (lr - lr_min) * (1 + math.cos(math.pi * min(1.0, max(0.0, progress))))


def run(args) -> int:
    from ..cores import passive_omp_wait

    passive_omp_wait()
    from ..datasets import open_dataset
    from ..datasets.mixture import open_mixture

    tc = from_args(args)
    return train(open_mixture(tc.data, tc.data_mix) if tc.data_mix else open_dataset(tc.data), tc)


def training_info(tc: TrainConfig, cfg, step: int, trained_s: float, final_val: dict | None) -> dict:
    """The manifest's `training` block: what this run did."""
    schedule = f"cosine over the {tc.minutes:g}-minute training-time budget" if tc.minutes else f"cosine over {tc.steps} steps"
    info = {"data": tc.data, **({"data_mix": tc.data_mix} if tc.data_mix else {}),
            "steps": step, "trained_minutes": round(trained_s / 60, 1), "batch_size": tc.batch_size,
            "lr": [tc.lr, tc.lr_min], "schedule": f"linear warmup {tc.warmup} steps, {schedule}",
            "ema_decay": tc.ema_decay, "viseme_weight": tc.viseme_weight, "augment": tc.augment,
            "silence_pad": tc.silence_pad, "state_noise": tc.state_noise, "seed": tc.seed,
            "audio_encoder": cfg.audio_encoder}
    if final_val:
        info["final_val"] = {k: (round(v, 5) if isinstance(v, float) else v) for k, v in final_val.items() if k != "kind"}
    return info


def plot_losses(out: Path) -> None:
    """loss.png of the run folder: the train and validation curves of metrics.jsonl."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(figsize=(7, 4))
    for kind, style in (("train", "-"), ("val", "o-")):
        r = [x for x in rows if x["kind"] == kind]
        for key in ("total", "diff", "rec", "vel", "lip", "viseme"):
            pts = [(x["step"], x[key]) for x in r if key in x]
            if pts:
                ax.plot(*zip(*pts), style, label=f"{kind} {key}", markersize=3, linewidth=1)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = out / "loss.tmp.png"
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out / "loss.png")


def train(ds, tc: TrainConfig) -> int:
    """The training loop on an opened FaceDataset (run() opens tc.data)."""
    import numpy as np
    import torch
    import torch.distributed as dist
    from tqdm import tqdm

    from ..files import TRAINING_INFO, write_json_atomic
    from ..model.checkpoint import CheckpointError, check_config, read_checkpoint, save_checkpoint
    from ..model.config import ModelConfig
    from ..model.face_policy import FacePolicy, count_parameters
    from .batches import SequencePool, augmented_loader

    # --- processes and devices --------------------------------------------------------------
    ddp = "WORLD_SIZE" in os.environ  # set by torchrun, also for a single process
    rank = int(os.environ.get("RANK", "0"))
    device = ("cuda" if torch.cuda.is_available() else "cpu") if tc.device == "auto" else tc.device
    if ddp:
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
        if device == "cuda":
            local = int(os.environ.get("LOCAL_RANK", "0"))
            torch.cuda.set_device(local)
            device = f"cuda:{local}"
    main_process = rank == 0
    torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed + rank)
    rng = np.random.default_rng(tc.seed + 1000 * rank)

    out = Path(tc.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = ModelConfig.from_dict({**ModelConfig(vertex_count=len(ds.template), fps=float(ds.fps),
                                               sample_rate=int(ds.sample_rate)).to_dict(), **tc.model})
    template = np.asarray(ds.template, np.float32)
    train_ids, val_ids = ds.ids("train"), ds.ids("val")
    if not train_ids:
        raise SystemExit(f"{tc.data}: the train split is empty")

    model = FacePolicy(cfg, template, ds.lip).to(device)
    ema = FacePolicy(cfg, template, ds.lip).to(device)
    ema.load_state_dict(model.state_dict())
    ema.requires_grad_(False)
    decay_params = [p for n, p in model.named_parameters() if p.dim() >= 2]
    other_params = [p for n, p in model.named_parameters() if p.dim() < 2]
    opt = torch.optim.AdamW([{"params": decay_params, "weight_decay": tc.weight_decay},
                             {"params": other_params, "weight_decay": 0.0}], lr=tc.lr, betas=(0.95, 0.999))
    step, total_steps, best_val = 0, tc.steps, float("inf")
    budget_s = tc.minutes * 60 if tc.minutes else None
    trained_s = 0.0  # training time so far, across resumptions
    last = out / "last.pt"
    if tc.resume:
        state = read_checkpoint(last)
        check_config(last, ModelConfig.from_dict(state["config"]), cfg)
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        opt.load_state_dict(state["optimizer"])
        step, total_steps = state["step"], state["total_steps"]
        budget_s, trained_s = state.get("budget_s"), state.get("trained_s", 0.0)
        best_val = state.get("best_val", best_val)
        if "numpy_rng" in state:
            rng.bit_generator.state = state["numpy_rng"]
        print(f"resumed {last} at step {step}/{total_steps}")
    elif last.exists():
        raise CheckpointError(f"{last} exists: pass --resume to continue that run, or choose another --out")
    elif tc.init:
        state = read_checkpoint(tc.init)
        check_config(tc.init, ModelConfig.from_dict(state["config"]), cfg)
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        print(f"weights from {tc.init} (its step {state['step']}); new optimiser and schedule")
    # find_unused_parameters: the viseme head sits idle on datasets without viseme labels.
    net = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True) if ddp else model

    if main_process:
        (out / "config.json").write_text(json.dumps({"model": cfg.to_dict(), "train": tc.to_dict()}, indent=1) + "\n")
        print(f"model: {count_parameters(model) / 1e6:.2f} M parameters; train {len(train_ids)} / val {len(val_ids)} sequences; "
              f"device {device}{' x%d (DDP)' % dist.get_world_size() if ddp else ''}")

    # --- data: a background thread keeps a queue of ready batches ---------------------------------
    load = augmented_loader(ds, tc.silence_pad, tc.augment)
    draw_weights = ds.draw_weights("train") if hasattr(ds, "draw_weights") else None
    pool = SequencePool(load, train_ids, tc.pool, rng, draw_weights)
    batches: queue.Queue = queue.Queue(maxsize=4)
    stop = threading.Event()

    def producer():
        while not stop.is_set():
            try:
                pool.refresh(tc.refresh)
                batches.put(pool.batch(cfg, template, tc.batch_size))
            except Exception as exc:  # surface data errors in the training loop
                batches.put(exc)
                return

    threading.Thread(target=producer, daemon=True).start()

    def to_device(batch):
        return {k: torch.from_numpy(v).to(device) for k, v in batch.items()}

    # A fixed validation set: same windows and diffusion noise every time, so the curve is comparable.
    val_batches = []
    if val_ids:
        vpool = SequencePool(lambda i, r: ds[i], val_ids, min(64, 4 * len(val_ids)), np.random.default_rng(12345))
        val_batches = [vpool.batch(cfg, template, tc.batch_size) for _ in range(4)]

    def validate(m) -> dict:
        m.eval()
        g = torch.Generator(device=device).manual_seed(777)
        sums: dict[str, float] = {}
        with torch.no_grad():
            for vb in val_batches:
                for k, v in m.losses(to_device(vb), tc.viseme_weight, generator=g).items():
                    sums[k] = sums.get(k, 0.0) + float(v) / len(val_batches)
        m.train()
        return sums

    def save(path: Path):
        save_checkpoint(path, {"config": cfg.to_dict(), "model": model.state_dict(), "ema": ema.state_dict(),
                               "optimizer": opt.state_dict(), "step": step, "total_steps": total_steps,
                               "budget_s": budget_s, "trained_s": trained_s,
                               "best_val": best_val, "numpy_rng": rng.bit_generator.state, "train_args": tc.to_dict()})
        write_json_atomic(out / TRAINING_INFO, training_info(tc, cfg, step, trained_s, last_val))

    def log(row: dict):
        with open(out / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    # --- the loop --------------------------------------------------------------------------------
    model.train()
    t_start = time.time()
    running: dict[str, float] = {}
    steps_here = 0
    last_val = None  # the latest validation losses, for the training info
    if main_process and val_batches and step == 0:
        log({"kind": "val", "step": 0, **validate(ema)})

    def finished() -> bool:
        done = torch.tensor([trained_s >= budget_s if budget_s else step >= total_steps], dtype=torch.int32)
        if ddp:  # rank 0's clock decides for everyone, or the ranks would disagree and hang
            dist.broadcast(done, 0)
        return bool(done.item())

    def progress() -> float:
        if budget_s:
            return trained_s / budget_s
        return (step - tc.warmup) / max(1, total_steps - tc.warmup)

    bar = tqdm(total=None if budget_s else total_steps, initial=step, disable=not main_process, dynamic_ncols=True)
    t_last = time.time()
    try:
        while not finished():
            item = batches.get()
            if isinstance(item, Exception):
                raise item
            batch = to_device(item)
            if tc.state_noise > 0:
                # Closed loop, the observed states are the model's own: teach it not to trust them blindly.
                offs = batch["states"] - model.template
                u = torch.rand(offs.shape[0], 1, 1, 1, device=device) * tc.state_noise
                batch["states"] = batch["states"] + u * offs.roll(1, dims=0)
            lr = lr_at(step, progress(), tc.lr, tc.lr_min, tc.warmup)
            for group in opt.param_groups:
                group["lr"] = lr
            losses = net(batch, tc.viseme_weight)
            if not torch.isfinite(losses["total"]):
                raise NonFiniteLoss(f"non-finite loss at step {step} ({ {k: v.item() for k, v in losses.items()} })")
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            decay = min(tc.ema_decay, (1 + step) / (10 + step))
            with torch.no_grad():
                for pe, pm in zip(ema.parameters(), model.parameters()):
                    pe.lerp_(pm, 1 - decay)
                for be, bm in zip(ema.buffers(), model.buffers()):
                    be.copy_(bm)
            step += 1
            steps_here += 1
            for k, v in losses.items():
                running[k] = running.get(k, 0.0) + v.item()
            bar.update(1)
            trained_s += time.time() - t_last
            last_step = finished()
            if main_process and step % tc.log_every == 0:
                row = {"kind": "train", "step": step, "lr": lr, "trained_s": round(trained_s, 1),
                       **{k: v / tc.log_every for k, v in running.items()}}
                running = {}
                log(row)
                bar.set_postfix(loss=f"{row['total']:.4f}", lr=f"{lr:.2e}")
            if main_process and (step % tc.val_every == 0 or last_step) and val_batches:
                v = validate(ema)
                last_val = {"step": step, **v}
                log({"kind": "val", "step": step, **v})
                best_val = min(best_val, v["total"])
                plot_losses(out)
            leaving = tc.stop_after is not None and steps_here >= tc.stop_after
            if main_process and (step % tc.ckpt_every == 0 or last_step or leaving):
                save(last)
            if leaving:
                break
            t_last = time.time()  # validation and checkpoint time is not training time
    except NonFiniteLoss as exc:
        print(f"\nstopping: {exc}; the last good checkpoint is {last if last.exists() else '(none yet)'}")
        return 1
    finally:
        stop.set()
        # A producer blocked on the full queue would never see `stop` and would keep its pool
        # alive (a leak per call when one process trains several runs): make room for its put.
        while not batches.empty():
            batches.get_nowait()
        bar.close()
        if ddp:
            dist.destroy_process_group()
    if main_process:
        print(f"done: {step} steps in {(time.time() - t_start) / 60:.1f} min; checkpoint {last}")
    return 0
