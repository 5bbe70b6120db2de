"""Training a depth run: ``RUN/config.json``, ``metrics.csv``, ``checkpoint.pt`` (every
``checkpoint_every`` steps, at a stop, on Ctrl-C / SIGTERM), ``final.pt`` and the test split's
``eval_test.{json,md}`` at the end.

Running the same command on the same ``--out`` resumes from ``checkpoint.pt`` and gives the run
an uninterrupted one would: batch order is a function of (seed, epoch), the flips of (seed,
step), and the encoder's stochastic depth draws from a forked torch RNG saved with each
checkpoint. ``max_steps`` stops early at a global step without changing the schedule, which
spans ``config.steps``.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from masslift.estimator.config import to_dict
from masslift.estimator.data import epoch_batches
from masslift.estimator.depth.checkpoint import load_checkpoint, save_checkpoint
from masslift.estimator.depth.config import DepthConfig
from masslift.estimator.depth.data import DepthViews, collate, flip_batch
from masslift.estimator.depth.evaluate import evaluate, write_report
from masslift.estimator.depth.model import (
    ARCH_FIELDS,
    build_model,
    config_with_init,
    load_pretrained,
)
from masslift.estimator.model import seeded_torch
from masslift.fileio import atomic_write_json, atomic_write_text, derive_seed, read_json


def learning_rate(step: int, config: DepthConfig) -> float:
    """Linear warm-up over ``warmup_steps``, then constant or cosine down to ``lr_min``."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    if config.schedule == "constant":
        return config.lr
    t = (step - config.warmup_steps) / max(config.steps - config.warmup_steps, 1)
    return config.lr_min + (config.lr - config.lr_min) * 0.5 * (1 + math.cos(math.pi * min(t, 1)))


def _resume(config: DepthConfig, out: Path):
    """``(config, state, pretrained)``: the checkpoint's run if there is one (after checking it
    is this run), else the requested config with the ``init`` model's architecture."""
    path = out / "checkpoint.pt"
    if path.exists():
        state = load_checkpoint(path)
        saved: DepthConfig = state["config"]
        requested = config
        if config.init:  # the architecture came from the init model when the run started
            requested = DepthConfig(
                **{**to_dict(config), **{k: getattr(saved, k) for k in ARCH_FIELDS}}
            )
        if saved != requested:
            a, b = to_dict(saved), to_dict(requested)
            diff = sorted(k for k in a if a[k] != b[k])
            raise ValueError(
                f"{path}: this run was started with a different configuration (differs in "
                f"{diff}); resume with the same options or choose another --out"
            )
        return saved, state, None
    if not config.init:
        return config, None, None
    pretrained = load_pretrained(config.init)
    return config_with_init(config, pretrained, f"--init {config.init}"), None, pretrained


class _Stop:
    """Turns SIGTERM into KeyboardInterrupt for the duration of a run (main thread only)."""

    def __enter__(self):
        self.previous = None
        try:
            self.previous = signal.signal(signal.SIGTERM, self._raise)
        except ValueError:  # not the main thread: leave signals alone
            pass
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)
        return False


def train(
    config: DepthConfig,
    train_sets: list[Dataset],
    test_set: Dataset | None,
    out_dir: str | Path,
    *,
    max_steps: int | None = None,
    workers: int = 0,
    progress: bool = True,
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """Train (or resume) a depth run in ``out_dir`` (bit-identical resumes on the CPU; CUDA
    kernels are not all deterministic).

    Returns ``{"steps", "finished", "metrics", "run_dir", "config"}``; ``metrics`` is the test
    summary once the run reaches ``config.steps`` (None before, or without a test set).
    """
    if not train_sets:
        raise ValueError("depth train: no training data given")
    out = Path(out_dir)
    config, state, pretrained = _resume(config, out)
    if state is not None and state["step"] >= config.steps and (out / "final.pt").exists():
        final = load_checkpoint(out / "final.pt")
        return _result(config, final["step"], True, final.get("metrics"), out)
    atomic_write_json(out / "config.json", to_dict(config))
    data = train_sets[0] if len(train_sets) == 1 else ConcatDataset(train_sets)
    views = DepthViews(data, config)
    device = torch.device(device)
    model = build_model(config, derive_seed(config.seed, "depth-init"), pretrained)
    if state is not None:
        model.load_state_dict(state["model"])
    model.to(device)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    step, history = 0, []
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        step, history = state["step"], list(state["history"])
    stop = min(config.steps, max_steps) if max_steps else config.steps
    skipped_path = out / "skipped.json"
    skipped = dict(read_json(skipped_path)) if skipped_path.exists() else {}
    loop = _Loop(config, model, optimizer, views, out, history, skipped, workers, progress)
    with seeded_torch(derive_seed(config.seed, "drop-path"), device), _Stop():
        if state is not None and state.get("rng_state") is not None:
            torch.set_rng_state(state["rng_state"])
        step = loop.run(step, stop)
    if step < config.steps:
        return _result(config, step, False, None, out)
    metrics = None
    if test_set is not None:
        rows, bad = evaluate(model, config, test_set, workers=workers, device=device)
        metrics = write_report(out, "test", config, rows, bad)
    save_checkpoint(out / "final.pt", model, config, step, history=history, metrics=metrics)
    return _result(config, step, True, metrics, out)


def _result(config, step, finished, metrics, out) -> dict[str, Any]:
    return {
        "steps": step,
        "finished": finished,
        "metrics": metrics,
        "run_dir": str(out),
        "config": config,
    }


class _Loop:
    """The step loop of :func:`train` with its logging and checkpointing."""

    def __init__(
        self, config, model, optimizer, views, out, history, skipped, workers, progress
    ) -> None:
        self.config, self.model, self.optimizer, self.views = config, model, optimizer, views
        self.out, self.history, self.skipped = out, history, skipped
        self.workers, self.progress = workers, progress
        self.losses: list[float] = []
        self.in_update = False
        self.step_rng: torch.Tensor | None = None  # the RNG as the current step found it
        self.clock = time.perf_counter()
        self.elapsed_s = history[-1]["elapsed_s"] if history else 0.0
        self.last_logged = history[-1]["step"] if history else 0

    def batches(self, step: int, stop: int):
        cfg = self.config
        per_epoch = len(epoch_batches([len(self.views)], cfg.batch_size, 0, cfg.seed))
        if per_epoch == 0:
            raise ValueError(f"depth train: {len(self.views)} training views make no batch")
        epoch = step // per_epoch
        while step < stop:
            epoch_plan = epoch_batches([len(self.views)], cfg.batch_size, epoch, cfg.seed)
            plan = [idx.tolist() for _, idx in epoch_plan][step - epoch * per_epoch :]
            plan = plan[: stop - step]
            # A generator of its own: a loader otherwise draws its worker seed from torch's
            # global RNG, which the encoder's stochastic depth also draws from.
            g = torch.Generator().manual_seed(derive_seed(cfg.seed, "loader", epoch))
            loader = DataLoader(
                self.views,
                batch_sampler=plan,
                num_workers=self.workers,
                collate_fn=collate,
                generator=g,
            )
            for batch in loader:
                yield batch
                step += 1
            epoch += 1

    def run(self, step: int, stop: int) -> int:
        self.step_rng = torch.get_rng_state()
        try:
            for batch in self.batches(step, stop):
                self.train_step(step, batch)
                step += 1
                self.in_update, self.step_rng = False, torch.get_rng_state()
                if step % self.config.log_every == 0 or step == stop:
                    self.log(step)
                if step % self.config.checkpoint_every == 0 and step < stop:
                    self.save(step)
        except KeyboardInterrupt:
            if not self.in_update:  # weights and step agree: keep the work done so far
                self.log(step)
                self.save(step, self.step_rng)
                print(f"depth train: stopped at step {step}, checkpointed", file=sys.stderr)
            raise
        self.save(step)
        return step

    def train_step(self, step: int, batch: dict[str, Any]) -> None:
        cfg = self.config
        new = {r["name"]: r["error"] for r in batch["skipped"] if r["name"] not in self.skipped}
        if new:
            self.skipped.update(new)
            atomic_write_json(self.out / "skipped.json", self.skipped)
        if batch["n"] == 0:
            return  # every view of this batch is unusable (recorded in skipped.json)
        g = torch.Generator().manual_seed(derive_seed(cfg.seed, "flip", step))
        device = next(self.model.parameters()).device
        inputs = {k: v.to(device) for k, v in flip_batch(batch, cfg.flip_p, g).items()}
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(step, cfg)
        self.model.train()
        _, loss = self.model(inputs["rgb"], inputs["target"], inputs["valid"])
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.in_update = True  # until run() has counted the step
        self.optimizer.step()
        self.losses.append(float(loss.detach()))

    def log(self, step: int) -> None:
        if step <= self.last_logged:
            return
        now = time.perf_counter()
        interval = now - self.clock
        self.elapsed_s += interval
        row = {
            "step": step,
            "lr": self.optimizer.param_groups[0]["lr"],
            "train_silog_loss": sum(self.losses) / len(self.losses) if self.losses else math.nan,
            "s_per_step": interval / (step - self.last_logged),
            "elapsed_s": self.elapsed_s,
        }
        self.history.append(row)
        self.clock, self.losses, self.last_logged = now, [], step
        atomic_write_text(self.out / "metrics.csv", pd.DataFrame(self.history).to_csv(index=False))
        if self.progress:
            print(
                f"depth train: step {step}/{self.config.steps}  silog {row['train_silog_loss']:.4f}"
                f"  lr {row['lr']:.2e}  {row['s_per_step']:.2f} s/step",
                file=sys.stderr,
                flush=True,
            )

    def save(self, step: int, rng_state: torch.Tensor | None = None) -> None:
        """checkpoint.pt at ``step``; ``rng_state``: the RNG as that step will find it (default
        now, between steps)."""
        save_checkpoint(
            self.out / "checkpoint.pt",
            self.model,
            self.config,
            step,
            optimizer=self.optimizer,
            rng_state=torch.get_rng_state() if rng_state is None else rng_state,
            history=self.history,
        )
