"""Seconds per training step of the twin under the options that may make training faster on a
CPU, measured in one sitting (the host changes between sessions: compare within one run only).

    .venv/bin/python graphs/phasornet/python/tools/train_speed.py [--variant lite] [--steps 3]
        [--only fp32,bf16,...]

Each option runs one warm-up step, then --steps timed steps of phasor-train's stage-1 step
(forward with the cost-volume probe, EHR + 10 x CE loss, backward, AdamW) on fixed procedural
batches, so data time is left out. Options: fp32; bf16 (autocast); channels_last (+ bf16);
compile (torch.compile, + bf16); threads1 (one thread instead of all); and the same pixels per
step as 2 x 256x320 and 8 x 64x320 instead of 4 x 128x320.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from phasornet import Config, PhasorNet
from phasornet.training import losses, procedural

OPTIONS = ("fp32", "bf16", "channels_last", "compile", "threads1", "batch2x256", "batch8x64")


def batch(n, h, w):
    g = torch.Generator().manual_seed(0)
    return procedural.scenes(n, h, w, 48.0, g)


def timed(model, data, steps, bf16, channels_last):
    opt = torch.optim.AdamW(model.parameters(), lr=1e-5)
    left, right, gt = data
    if channels_last:
        left, right = (
            left.contiguous(memory_format=torch.channels_last),
            right.contiguous(memory_format=torch.channels_last),
        )
    times = []
    for i in range(steps + 1):
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = model(left, right, probes=True)
            loss, _ = losses.stage1_loss(out, gt, float(model.cfg.max_disp))
            loss = loss + 10 * losses.cost_volume_loss(out["probe.cost_volume"], gt)
        opt.zero_grad(set_to_none=True)
        loss.float().backward()
        opt.step()
        if i:  # the first is a warm-up
            times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variant", default="lite")
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--only", default=",".join(OPTIONS))
    a = p.parse_args()
    threads = torch.get_num_threads()
    results = {}
    for option in a.only.split(","):
        if option not in OPTIONS:
            p.error(f"--only {option}: one of {', '.join(OPTIONS)}")
        torch.manual_seed(0)
        model = PhasorNet(Config.variant(a.variant)).train()
        n, h, w = {"batch2x256": (2, 256, 320), "batch8x64": (8, 64, 320)}.get(option, (4, 128, 320))
        data = batch(n, h, w)
        torch.set_num_threads(1 if option == "threads1" else threads)
        bf16 = option in ("bf16", "channels_last", "compile")
        if option == "channels_last":  # the 4-D conv weights only: ODConv's bank is 5-D
            for m in model.modules():
                if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
                    m.to(memory_format=torch.channels_last)
        if option == "compile":
            model = torch.compile(model)
            model.cfg = model._orig_mod.cfg
        try:
            seconds = timed(model, data, a.steps, bf16, option == "channels_last")
        except Exception as e:  # an option this torch or CPU cannot run is reported, not fatal
            results[option] = {"error": f"{type(e).__name__}: {str(e)[:200]}"}
            print(option, results[option], flush=True)
            continue
        results[option] = {
            "seconds_per_step": round(seconds, 3),
            "batch": [n, h, w],
            "threads": torch.get_num_threads(),
        }
        print(option, results[option], flush=True)
    torch.set_num_threads(threads)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
