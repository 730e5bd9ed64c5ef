"""Forward ms/frame of the keypoint model per backbone (and a training step), on this machine.

    .venv/bin/python bench/model_speed.py                       # all variants, 960x540, batch 1 and 8
    .venv/bin/python bench/model_speed.py --variants w18_small --size 480x270 --train
    .venv/bin/python bench/model_speed.py --variants w18_small,efficientnet_lite0 --size 480x270 --head-channels 64

Prints one line per (variant, batch, precision); ``--train`` also times forward + backward + Adam step.
"""

from __future__ import annotations

import argparse
import time

import torch

from pitchcal.models.heads import KeypointModel, ModelConfig
from pitchcal.models.hrnet import HRNET_VARIANTS


def _time(fn, repeats: int) -> float:
    fn()  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t) / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(HRNET_VARIANTS),
                    help="comma-separated backbones: HRNet variants and/or efficientnet_lite0")
    ap.add_argument("--size", default="960x540", help="input WxH")
    ap.add_argument("--batches", default="1,8", help="comma-separated batch sizes")
    ap.add_argument("--head-channels", type=int, default=0, help="hidden head width (0 = the paper's)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--repeats", type=int, default=2, help="timed repeats after one warm-up")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--train", action="store_true", help="also time a training step (forward+backward+Adam)")
    ap.add_argument("--precisions", default="fp32,bf16", help="comma-separated: fp32 and/or bf16 (autocast)")
    ap.add_argument("--max-batch-params", type=float, default=1e9,
                    help="only batch 1 for variants with more than this many million parameters")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.split("x"))
    dev = torch.device(args.device)
    precisions = args.precisions.split(",")
    print(f"device {dev}, threads {torch.get_num_threads()}, input {w}x{h}")
    for variant in args.variants.split(","):
        model = KeypointModel(ModelConfig(backbone=variant, head_channels=args.head_channels)).to(dev)
        model = model.to(memory_format=torch.channels_last)
        n_par = sum(p.numel() for p in model.parameters()) / 1e6
        for batch in (int(b) for b in args.batches.split(",")):
            if batch > 1 and n_par > args.max_batch_params:
                continue
            x = torch.rand(batch, 3, h, w, device=dev).contiguous(memory_format=torch.channels_last)
            for prec in precisions:
                amp = prec == "bf16"
                model.eval()

                def fwd(model=model, x=x, amp=amp) -> None:
                    with torch.no_grad(), torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
                        model(x)
                    if dev.type == "cuda":
                        torch.cuda.synchronize()

                ms = 1000 * _time(fwd, args.repeats) / batch
                line = f"{variant:13s} {n_par:6.2f} M params  batch {batch:3d}  {prec}  forward {ms:8.1f} ms/frame"
                if args.train:
                    model.train()
                    opt = torch.optim.Adam(model.parameters(), 1e-4)

                    def step(model=model, x=x, amp=amp, opt=opt) -> None:
                        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
                            y = model(x)
                        y.float().square().mean().backward()
                        opt.step()
                        opt.zero_grad()

                    line += f"  train step {1000 * _time(step, args.repeats) / batch:8.1f} ms/frame"
                print(line, flush=True)


if __name__ == "__main__":
    main()
