#!/usr/bin/env python3
"""The peer of `symoflow bench model`: the same Inter-M network (model/src/net/mod.rs: the
same sub-layers, widths and token layout) written in PyTorch, random weights, timed on the
same work: one forward of a 64-frame two-person window with the CFG pair batched, one
sliding-window hop (32-frame window, 2 guided forwards) and a 1024^3 matmul; f32, and the
model in bf16 where the CPU has native bf16 (otherwise PyTorch emulates it: reported, slow).

Not part of the tests (PyTorch is a 5 GB install). Set up once:
    python3 -m venv /tmp/torch-venv && /tmp/torch-venv/bin/pip install torch numpy
Run beside the Rust figures, one after the other, on an idle machine:
    /tmp/torch-venv/bin/python scripts/bench_pytorch.py --config paper --threads 2 --out out/bench/pytorch-paper.json
    target/release/symoflow bench model --config paper --out out/bench/model-paper.json
"""

import argparse
import json
import math
import statistics
import time

import torch
import torch.nn.functional as F
from torch import nn

CONFIGS = {
    # width, heads, blocks, ffn, code_embed_dim, codebook, text_dim (model/src/config.rs)
    "paper": dict(width=384, heads=6, blocks=6, ffn=1024, code_embed=512, codebook=1024, text_dim=384),
    "small": dict(width=128, heads=4, blocks=2, ffn=256, code_embed=128, codebook=512, text_dim=384),
}
LATENT_JOINTS = 5


class Attention(nn.Module):
    def __init__(self, w, heads):
        super().__init__()
        self.q, self.k, self.v, self.o = (nn.Linear(w, w) for _ in range(4))
        self.heads = heads

    def forward(self, x, kv=None):
        kv = x if kv is None else kv
        b, lq, w = x.shape
        lk = kv.shape[1]
        h = self.heads
        q = self.q(x).view(b, lq, h, w // h).transpose(1, 2)
        k = self.k(kv).view(b, lk, h, w // h).transpose(1, 2)
        v = self.v(kv).view(b, lk, h, w // h).transpose(1, 2)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.o(out.transpose(1, 2).reshape(b, lq, w))


class Ffn(nn.Module):
    def __init__(self, w, f):
        super().__init__()
        self.up, self.down = nn.Linear(w, f), nn.Linear(f, w)

    def forward(self, x):
        return self.down(F.gelu(self.up(x)))


def ln(x):
    return F.layer_norm(x, x.shape[-1:], eps=1e-6)


def modulate(x, shift, scale):
    return x * (1 + scale[:, None]) + shift[:, None]


class Block(nn.Module):
    def __init__(self, w, heads, f):
        super().__init__()
        self.modulation = nn.Linear(w, 15 * w)
        self.global_attn, self.spatial, self.temporal, self.cross = (
            Attention(w, heads) for _ in range(4)
        )
        self.ffn_global, self.ffn_out = Ffn(w, f), Ffn(w, f)

    def forward(self, h, c, n, j):
        b, length, w = h.shape
        per = n * j
        m = self.modulation(F.silu(c)).view(b, 15, w)
        sub = lambda s: (m[:, 3 * s], m[:, 3 * s + 1], m[:, 3 * s + 2])
        sh, sc, g = sub(0)
        h = h + g[:, None] * self.global_attn(modulate(ln(h), sh, sc))
        sh, sc, g = sub(1)
        h = h + g[:, None] * self.ffn_global(modulate(ln(h), sh, sc))
        cond, sep, gen = h[:, :per], h[:, per : per + 1], h[:, per + 1 :]
        persons = torch.cat([cond, gen], 0)
        sh, sc, g = sub(2)
        x = modulate(ln(persons), torch.cat([sh, sh]), torch.cat([sc, sc]))
        spatial = self.spatial(x.reshape(2 * b * n, j, w)).reshape(2 * b, per, w)
        t_in = x.reshape(2 * b, n, j, w).transpose(1, 2).reshape(2 * b * j, n, w)
        temporal = (
            self.temporal(t_in).reshape(2 * b, j, n, w).transpose(1, 2).reshape(2 * b, per, w)
        )
        persons = persons + (spatial + temporal) * torch.cat([g, g])[:, None]
        cond, gen = persons[:b], persons[b:]
        sh, sc, g = sub(3)
        gen = gen + g[:, None] * self.cross(modulate(ln(gen), sh, sc), ln(cond))
        h = torch.cat([cond, sep, gen], 1)
        sh, sc, g = sub(4)
        return h + g[:, None] * self.ffn_out(modulate(ln(h), sh, sc))


class InterM(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        w = cfg["width"]
        self.w, self.codebook = w, cfg["codebook"]
        self.code_embedding = nn.Embedding(cfg["codebook"] + 2, cfg["code_embed"])
        self.code_proj = nn.Linear(cfg["code_embed"], w)
        self.roles = nn.Parameter(torch.randn(2, w) * 0.02)
        self.text_proj = nn.Linear(cfg["text_dim"], w)
        self.null_text = nn.Parameter(torch.zeros(cfg["text_dim"]))
        self.time_in, self.time_out = nn.Linear(w, w), nn.Linear(w, w)
        self.blocks = nn.ModuleList(
            Block(w, cfg["heads"], cfg["ffn"]) for _ in range(cfg["blocks"])
        )
        self.head_in, self.head_mod = nn.Linear(w, w), nn.Linear(w, 2 * w)
        self.head_out = nn.Linear(w, cfg["codebook"])

    def forward(self, x_t, z_cond, text, keep, t):
        b, n, j = x_t.shape
        per, w = n * j, self.w
        sep = torch.full((b, 1), self.codebook, dtype=torch.long)
        ids = torch.cat([z_cond.reshape(b, per), sep, x_t.reshape(b, per)], 1)
        h = self.code_proj(self.code_embedding(ids))
        pos = torch.zeros(2 * per + 1, w, dtype=h.dtype)  # the grid encoding's cost is nil
        pos[:per] += self.roles[0]
        pos[per + 1 :] += self.roles[1]
        h = h + pos
        text = text * keep + self.null_text * (1 - keep)
        half = w // 2
        freqs = torch.exp(-math.log(10000) * torch.arange(half) / half).to(h.dtype)
        arg = t[:, None] * 1000 * freqs
        temb = self.time_out(F.silu(self.time_in(torch.cat([arg.sin(), arg.cos()], 1))))
        c = self.text_proj(text) + temb
        for blk in self.blocks:
            h = blk(h, c, n, j)
        x = ln(F.gelu(self.head_in(h[:, per + 1 :])))
        m = self.head_mod(F.silu(c)).view(b, 2, w)
        return self.head_out(modulate(x, m[:, 0], m[:, 1]))


def timed(fn, warmup, reps):
    for _ in range(warmup):
        fn()
    ms = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - start) * 1e3)
    return {"median_ms": statistics.median(ms), "min_ms": min(ms), "max_ms": max(ms), "repetitions": reps}


def guided(net, steps, dtype, cfg):
    b = 2  # the CFG pair
    x = torch.randint(0, cfg["codebook"], (b, steps, LATENT_JOINTS))
    z = torch.randint(0, cfg["codebook"], (b, steps, LATENT_JOINTS))
    text = torch.randn(b, cfg["text_dim"], dtype=dtype)
    keep = torch.tensor([[1.0], [0.0]], dtype=dtype)
    t = torch.full((b,), 0.5, dtype=dtype)
    return lambda: net(x, z, text, keep, t)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper", choices=sorted(CONFIGS))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repetitions", type=int, default=10)
    ap.add_argument("--out")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = CONFIGS[args.config]
    report = {
        "torch": torch.__version__,
        "threads": args.threads,
        "config": args.config,
        "mkldnn_bf16": bool(torch.backends.mkldnn.is_available()),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    for name, dtype in [("f32", torch.float32), ("bf16", torch.bfloat16)]:
        net = InterM(cfg).eval().to(dtype)
        with torch.inference_mode():
            fwd = guided(net, 16, dtype, cfg)
            hop_fwd = guided(net, 8, dtype, cfg)
            report[name] = {
                "forward_64_frames_cfg_pair": timed(fwd, 2, args.repetitions),
                # The sampler's own work between the two forwards is not counted here.
                "hop_32_frames_2_steps": timed(lambda: (hop_fwd(), hop_fwd()), 1, args.repetitions),
            }
            a = torch.randn(1024, 1024, dtype=dtype)
            mm = timed(lambda: a @ a, 2, args.repetitions)
            mm["gflop_per_s"] = 2 * 1024**3 / (mm["median_ms"] * 1e-3) / 1e9
            report[name]["matmul_1024"] = mm
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
