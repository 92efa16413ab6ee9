"""phasor-train: trains the PhasorNet twin with the paper's losses and writes weights that
`phasor-export --weights` loads as they are.

Stage 0 (not in the paper; docs/training.md) is a warm-up of the feature module alone: the
cross-entropy of the raw 1/4 cost volume against the ground-truth hypothesis
(losses.cost_volume_loss). Here, without it, stage 1 settled on a constant disparity. Stage 1
trains everything with L_total (losses.stage1_loss); stage 2 starts from stage-1 weights
(--init), freezes the feature and cost-volume modules (`feature`, `c2f`) and trains GCFRM with
losses.stage2_loss. AdamW (0.9, 0.999), weight decay 1e-4, OneCycle to --lr with a linear
warm-up over --warmup of the steps and cosine annealing, as in the paper.

OUT/ receives `checkpoint.pt` (model, optimiser, schedule, every RNG; written atomically every
--checkpoint-every steps and at the end), `log.jsonl` (one line per step: the loss, its parts,
the learning rate, seconds), and at the end `weights.safetensors` plus `weights.json` (how the
weights were trained). Running the same command again resumes from the checkpoint and continues
exactly as an uninterrupted run would.

Under torchrun (`torchrun --nproc-per-node N phasor-train ...`, gloo on CPUs, NCCL with --device
cuda) the same command trains with DistributedDataParallel: --batch is the global batch, split
evenly across the ranks, and each step equals one process's on that batch (distributed.py). Only
rank 0 writes.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import torch

from ..config import Config
from ..cost_volume import cost_volume, soft_argmin
from ..model import OUTPUTS, PhasorNet, normalise
from . import augment, camera, datasets, distributed, indoor, losses, photo_scenes, photos, procedural
from .arguments import fail, parser
from .files import atomic_write_bytes
from .loading import atomic_save, load_weights, trainable

CHECKPOINT = "checkpoint.pt"


class Trainer:
    def __init__(self, args, cfg: Config, rank: int = 0, world_size: int = 1):
        self.args, self.cfg = args, cfg
        self.rank, self.world_size = rank, world_size
        self.device = torch.device(args.device)
        torch.manual_seed(args.seed)
        self.model = PhasorNet(cfg).to(self.device)
        self.fresh = []  # the model's tensors that --init lacked (--init-partial)
        if args.init:
            self.fresh = load_weights(self.model, args.init, args.init_partial, quiet=rank != 0)
            if self.fresh and rank == 0:
                listed = ", ".join(self.fresh[:4]) + (", ..." if len(self.fresh) > 4 else "")
                print(
                    f"phasor-train: --init lacks {len(self.fresh)} tensors ({listed}); they start fresh",
                    file=sys.stderr,
                )
        if args.channels_last:  # the 4-D conv weights only: ODConv's weight bank is 5-D
            for m in self.model.modules():
                if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
                    m.to(memory_format=torch.channels_last)
        params = trainable(self.model, args.stage)
        self.params = params
        # what the step runs: the model itself, or its DDP wrapper (stage 0 trains `feature` alone)
        self.net, self.feature_net = self.model, self.model.feature
        if world_size > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            distributed.gather_batch_norms(self.model)
            ids = [self.device.index] if self.device.type == "cuda" else None
            if args.stage == 0:
                self.feature_net = DDP(self.model.feature, device_ids=ids)
            else:
                self.net = DDP(self.model, device_ids=ids)
        self.optimizer = torch.optim.AdamW(params, lr=args.lr, betas=(0.9, 0.999), weight_decay=args.weight_decay)
        self.schedule = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer,
            max_lr=args.lr,
            total_steps=args.steps,
            pct_start=args.warmup,
            anneal_strategy="cos",
            cycle_momentum=False,
        )
        self.data_rng = torch.Generator(device=self.device).manual_seed(args.seed + 1)
        self.sample_rng = torch.Generator().manual_seed(args.seed + 2)  # dataset picks and crops, on CPU
        self.scene_rng = np.random.default_rng(args.seed + 3)  # the photo scenes and camera effects
        self.sources = []
        pools = {}
        for name, root in datasets.parse_sources(args.data):
            if name in datasets.PHOTO_SOURCES:
                if root not in pools:
                    pools[root] = photos.load(root, "train")
                self.sources.append((name, pools[root]))
            else:
                self.sources.append((name, datasets.samples(name, root) if root else None))
        self.step = 0

    def state(self) -> dict:
        return {
            "step": self.step,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "schedule": self.schedule.state_dict(),
            "data_rng": self.data_rng.get_state(),
            "sample_rng": self.sample_rng.get_state(),
            "scene_rng": json.dumps(self.scene_rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None,
            "args": {k: str(v) for k, v in vars(self.args).items()},
            "config": self.cfg.to_dict(),
        }

    def restore(self, state: dict) -> None:
        self.step = state["step"]
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.schedule.load_state_dict(state["schedule"])
        self.data_rng.set_state(state["data_rng"])
        self.sample_rng.set_state(state["sample_rng"])
        if "scene_rng" in state:  # checkpoints from before the photo scenes have none
            self.scene_rng.bit_generator.state = json.loads(state["scene_rng"])
        torch.set_rng_state(state["torch_rng"])
        if state.get("cuda_rng") is not None and self.device.type == "cuda":
            torch.cuda.set_rng_state_all(state["cuda_rng"])

    def batch(self):
        a = self.args
        h, w = a.crop
        picks = torch.randint(0, len(self.sources), (a.batch,), generator=self.sample_rng).tolist()
        procedural_count = sum(self.sources[i][0] == "procedural" for i in picks)
        items = []
        if procedural_count:
            drawn = procedural.scenes(procedural_count, h, w, a.data_max_disp, self.data_rng, self.device)
            items += [tuple(t[i : i + 1] for t in drawn) for i in range(procedural_count)]
        for i in picks:
            name, samples = self.sources[i]
            if name == "procedural":
                continue
            if name in datasets.PHOTO_SOURCES:
                items.append(self.photo_scene(name, samples, h, w))
                continue
            sample = samples[int(torch.randint(0, len(samples), (), generator=self.sample_rng))]
            try:
                left, right, gt = (torch.from_numpy(x)[None] for x in datasets.load(sample))
            except (OSError, datasets.LayoutError) as e:
                fail(f"--data {name}: {e}")
            items.append(
                tuple(t.to(self.device) for t in augment.scale_and_crop(left, right, gt, (h, w), self.sample_rng))
            )
        left, right, disp = (torch.cat(parts) for parts in zip(*items, strict=True))
        left, right = augment.photometric(left, right, self.data_rng)
        right = augment.eraser(right, self.data_rng)
        if self.args.channels_last:
            left, right = (t.contiguous(memory_format=torch.channels_last) for t in (left, right))
        return left, right, disp

    def photo_scene(self, name, pool, h, w):
        if name in ("indoor", "indoor-near"):  # a room, seen by a stereo camera: its effects on both views
            v = indoor.scene(self.scene_rng, pool, h, w, self.args.photo_max_disp, near=name == "indoor-near")
            left, right = v.left, v.right
            if self.scene_rng.random() < self.args.camera_effects:
                left, right = camera.pair(self.scene_rng, left, right)
            left, right = np.clip(left, 0, 255), np.clip(right, 0, 255)  # lamps and windows clip
        else:
            kind = name.removeprefix("photo-")
            v = photo_scenes.scene(self.scene_rng, pool, h, w, self.args.photo_max_disp, kind)
            left, right = v.left, v.right
            if self.scene_rng.random() < self.args.camera_effects:
                right = camera.effects(self.scene_rng, right)
        to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).permute(2, 0, 1)[None].float().to(self.device)  # noqa: E731
        return to(left), to(right), torch.from_numpy(v.disparity)[None, None].to(self.device)

    def gathered(self, t):
        return distributed.gather(t) if self.world_size > 1 else t

    def cost_volume_step(self, left, right, gt):
        """Stage 0: the features and the raw 1/4 volume only. The disparity reported is the
        volume's soft-argmin, upsampled."""
        feats = self.feature_net(normalise(left), normalise(right))
        cv = self.gathered(cost_volume(feats[2][0], feats[2][1], self.cfg.max_disp // 4))
        d = losses.to_full_size(soft_argmin(cv, 4.0), gt)
        return losses.cost_volume_loss(cv, gt), {"disparity": d}

    def train_step(self) -> dict:
        self.model.train()
        if self.args.stage == 2:  # frozen modules keep inference behaviour
            self.model.feature.eval()
            self.model.c2f.eval()
        t0 = time.perf_counter()
        left, right, gt = self.batch()
        if self.world_size > 1:  # every rank drew the global batch; each trains on its slice
            left, right = (distributed.local(t, self.rank, self.world_size) for t in (left, right))
        t_data = time.perf_counter() - t0
        autocast = torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.args.bf16)
        with autocast:
            loss, outputs, parts = self.forward_and_loss(left, right, gt)
        if not torch.isfinite(loss):
            fail(f"step {self.step + 1}: the loss is {float(loss)}; lower --lr or check --init")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.sqrt(sum(p.grad.double().pow(2).sum() for p in self.params if p.grad is not None))
        self.optimizer.step()
        lr = self.schedule.get_last_lr()[0]
        self.schedule.step()
        self.step += 1
        valid = losses.valid_mask(gt, float(self.cfg.max_disp))
        epe = float((outputs["disparity"].detach().float() - gt).abs()[valid].mean())
        return {
            "step": self.step,
            "loss": loss.item(),
            "epe": epe,
            "lr": lr,
            "grad_norm": float(grad_norm),
            **parts,
            "seconds": time.perf_counter() - t0,
            "data_seconds": t_data,
        }

    def forward_and_loss(self, left, right, gt):
        if self.args.stage == 0:
            loss, outputs = self.cost_volume_step(left, right, gt)
            parts = {"cost_volume.ce": loss.item()}
        else:
            volume_terms = [
                (weight, probe, fn, part)
                for weight, probe, fn, part in (
                    (self.args.cost_volume_loss, "probe.cost_volume", losses.cost_volume_loss, "cost_volume.ce"),
                    (self.args.fine_volume_loss, "probe.c2f.cvr1", losses.fine_volume_loss, "fine_volume.ce"),
                )
                if weight > 0
            ]
            outputs = self.net(left, right, probes=bool(volume_terms))
            # the losses read the outputs and the volumes: on the global batch under DDP
            kept = set(OUTPUTS) | {probe for _, probe, _, _ in volume_terms}
            outputs = {k: self.gathered(v) for k, v in outputs.items() if k in kept}
            loss_fn = losses.stage1_loss if self.args.stage == 1 else losses.stage2_loss
            loss, parts = loss_fn(outputs, gt, float(self.cfg.max_disp))
            for weight, probe, fn, part in volume_terms:
                ce = fn(outputs[probe], gt)
                loss = loss + weight * ce
                parts[part] = ce.item()
        return loss.float(), outputs, parts


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        return run(argv)
    except (datasets.LayoutError, photos.PhotoError) as e:
        fail(str(e))
    except OSError as e:  # a full disk, a folder that went away, a file that cannot be read
        if debug:
            raise
        where = f"{e.filename}: " if e.filename else ""
        fail(f"{where}{e.strerror or e}")
    except Exception as e:  # anything else is a bug or an environment problem: one line, unless --debug
        if debug:
            raise
        fail(f"{type(e).__name__}: {e} (run again with --debug for the traceback)")


def run(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.until is not None and args.until > args.steps:
        fail(f"--until {args.until}: at most --steps {args.steps}")
    if args.init_partial and not args.init:
        fail("--init-partial: needs --init")
    if not 0 < args.data_max_disp < args.crop[1]:
        fail(f"--data-max-disp {args.data_max_disp}: must be above 0 and below the crop width")
    try:
        device = torch.device(args.device)
    except RuntimeError as e:
        fail(f"--device {args.device}: {e}")
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (device.index or 0) >= count:
            fail(f"--device {args.device}: PyTorch sees {count} CUDA device(s) here")
    elif device.type != "cpu":
        fail(f"--device {args.device}: cpu or cuda[:N]")
    rank, world_size, local_rank = distributed.world()
    if world_size > 1:
        if args.batch % world_size:
            fail(f"--batch {args.batch}: the global batch must split evenly over the {world_size} ranks")
        if device.type == "cuda" and device.index is None:
            args.device = f"cuda:{local_rank}"  # one GPU per rank
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        cfg = Config.load(args.config, args.variant) if args.config else Config.variant(args.variant or "default")
    except ValueError as e:
        fail(str(e))
    uses_photos = any(name in datasets.PHOTO_SOURCES for name, _ in datasets.parse_sources(args.data))
    if uses_photos and not 0 < args.photo_max_disp < min(args.crop[1], cfg.max_disp):
        fail(
            f"--photo-max-disp {args.photo_max_disp}: must be above 0 and below both the crop width "
            f"{args.crop[1]} and the model's max_disp {cfg.max_disp}"
        )
    if args.data_max_disp >= cfg.max_disp:
        fail(f"--data-max-disp {args.data_max_disp}: must be below the model's max_disp {cfg.max_disp}")
    if args.out.exists() and not args.out.is_dir():
        fail(f"{args.out}: exists and is not a folder")
    if args.export_checkpoint and not (args.out / CHECKPOINT).is_file():
        fail(f"--export-checkpoint: {args.out / CHECKPOINT} does not exist")
    args.out.mkdir(parents=True, exist_ok=True)
    if world_size > 1:
        distributed.start(args.device)
    writer = rank == 0  # every rank holds the same state; one writes it
    trainer = Trainer(args, cfg, rank, world_size)  # a bad dataset or photo folder: main's one line
    ckpt = args.out / CHECKPOINT
    if ckpt.exists():
        try:
            state = torch.load(ckpt, map_location=trainer.device, weights_only=True)
        except Exception as e:
            fail(f"{ckpt}: cannot read the checkpoint: {e}")
        needed = ("step", "model", "optimizer", "schedule", "data_rng", "sample_rng", "torch_rng", "args")
        missing = [k for k in needed if not isinstance(state, dict) or k not in state]
        if missing:
            fail(f"{ckpt}: not a phasor-train checkpoint (no {', '.join(missing)}); use another output folder")
        saved = state["args"]
        for key in (
            "stage",
            "cost_volume_loss",
            "fine_volume_loss",
            "steps",
            "batch",
            "crop",
            "lr",
            "seed",
            "data",
            "data_max_disp",
            "photo_max_disp",
            "camera_effects",
        ):
            # a key the checkpoint predates must be at its default
            was = saved.get(key, str(parser().get_default(key)))
            if was != str(getattr(args, key)):
                fail(
                    f"{ckpt} was written with --{key.replace('_', '-')} {was}, not "
                    f"{getattr(args, key)}; use another folder or the same arguments"
                )
        trainer.restore(state)
        if not args.export_checkpoint and writer:
            print(f"phasor-train: resuming {ckpt} at step {trainer.step} of {args.steps}", file=sys.stderr)
    if args.export_checkpoint:
        if writer:
            write_weights(trainer, args)
        print(
            f"phasor-train: wrote {args.out / 'weights.safetensors'} from step {trainer.step} of {args.steps}",
            file=sys.stderr,
        )
        return 0
    log_path = args.out / "log.jsonl"
    # a run killed between checkpoints logged steps the resumed run will take again
    if writer and log_path.exists():
        kept = [line for line in log_path.read_text().splitlines() if line and json.loads(line)["step"] <= trainer.step]
        atomic_write_bytes(log_path, "".join(line + "\n" for line in kept).encode())
    from tqdm import tqdm

    bar = tqdm(
        total=args.steps, initial=trainer.step, disable=args.no_progress or not writer, unit="step", dynamic_ncols=True
    )
    with open(log_path, "a") if writer else open(os.devnull, "w") as log:
        stop = min(args.steps, args.until) if args.until else args.steps
        while trainer.step < stop:
            record = trainer.train_step()
            log.write(json.dumps(record) + "\n")
            log.flush()
            bar.set_postfix(loss=f"{record['loss']:.2f}", epe=f"{record['epe']:.2f}", lr=f"{record['lr']:.1e}")
            bar.update(1)
            if writer and (trainer.step % args.checkpoint_every == 0 or trainer.step == stop):
                atomic_save(trainer.state(), ckpt)
    bar.close()
    if trainer.step < args.steps:
        if writer:
            print(f"phasor-train: stopped at step {trainer.step} of {args.steps}; run again to go on", file=sys.stderr)
        return 0
    if writer:
        write_weights(trainer, args)
    return 0


def write_weights(trainer: Trainer, args) -> None:
    from safetensors.torch import save

    state = {k: v.detach().cpu().contiguous() for k, v in trainer.model.state_dict().items()}
    # phasor-export takes the architecture from here when given no --config or --variant
    atomic_write_bytes(args.out / "weights.safetensors", save(state, metadata=trainer.cfg.metadata()))
    label = {
        "trained_by": "phasor-train",
        "stage": args.stage,
        "cost_volume_loss": args.cost_volume_loss,
        "fine_volume_loss": args.fine_volume_loss,
        "steps": trainer.step,
        "steps_planned": args.steps,
        "batch": args.batch,
        "crop": list(args.crop),
        "data": args.data.replace("procedural", f"procedural scenes (disparities 0..{args.data_max_disp:g} px)"),
        "photo_max_disp": args.photo_max_disp,
        "camera_effects": args.camera_effects,
        "bf16": args.bf16,
        "channels_last": args.channels_last,
        "init": str(args.init) if args.init else None,
        "init_fresh": trainer.fresh,
        "config": trainer.cfg.to_dict(),
        "device": str(trainer.device),
    }
    atomic_write_bytes(args.out / "weights.json", (json.dumps(label, indent=2) + "\n").encode())


if __name__ == "__main__":
    raise SystemExit(main())
