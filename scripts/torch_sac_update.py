"""The peer of `contrairl-gpu bench --only sac`: one SAC update of 12 HalfCheetah agents (obs 17,
act 6) written in PyTorch, at the quick preset's sizes ([64, 64], batch 256) and the paper's
([256, 256], batch 1024), two ways:

- `batched`: every agent's actor, twin critics and target critics as one ensemble per role
  (weights (M, in, out), `torch.baddbmm`), one Adam per role over the stacked parameters, the
  actor's loss through critics whose weights take no gradient (what the engine does);
- `per-agent`: 12 independent agents of `nn.Linear` layers updated one after the other, as 12
  Stable-Baselines3 agents would run (SB3's order: entropy coefficient, critics, actor through
  the critics, Polyak).

Both follow SB3's SAC: target y = r + γ(1 − d)(min Q′(s′, a′) − α log π(a′|s′)), α learned with
target entropy −act, Adam 3e-4, τ = 0.005. Prints one JSON object: median ms per update, its
GFLOP/s (the same GEMM count as the engine's `Sac::update_flops`) and torch's own 2048² matmul
rate on the same threads. Used by scripts/peer-bench.sh.
"""

import argparse
import json
import statistics
import time

import torch
from torch import nn

M, OBS, ACT = 12, 17, 6
GAMMA, TAU, LR = 0.99, 0.005, 3e-4


def gemm_flops(sizes, models, batch):
    """Forward flops of an MLP of `sizes` over `models` nets, and of its first layer."""
    per = [2.0 * batch * i * o * models for i, o in zip(sizes[:-1], sizes[1:])]
    return sum(per), per[0]


def update_flops(hidden, batch):
    """The engine's count: actor 4 F_A − F_A1, twin critics 6 F_C − F_C1 (docs in update.rs)."""
    fa, fa1 = gemm_flops([OBS, hidden, hidden, 2 * ACT], M, batch)
    fc, fc1 = gemm_flops([OBS + ACT, hidden, hidden, 1], 2 * M, batch)
    return 4 * fa - fa1 + 6 * fc - fc1


class Ensemble(nn.Module):
    """`models` ReLU MLPs of `sizes`, x (models, B, in) → (models, B, out)."""

    def __init__(self, models, sizes):
        super().__init__()
        self.w = nn.ParameterList()
        self.b = nn.ParameterList()
        for i, o in zip(sizes[:-1], sizes[1:]):
            bound = i ** -0.5
            self.w.append(nn.Parameter(torch.empty(models, i, o).uniform_(-bound, bound)))
            self.b.append(nn.Parameter(torch.empty(models, 1, o).uniform_(-bound, bound)))

    def forward(self, x):
        n = len(self.w)
        for k, (w, b) in enumerate(zip(self.w, self.b)):
            x = torch.baddbmm(b, x, w)
            if k + 1 < n:
                x = torch.relu(x)
        return x


def squashed_sample(head):
    """SB3's squashed Gaussian: a = tanh(μ + σ ε), log π(a|s) summed over the action."""
    mean, log_std = head.split(ACT, dim=-1)
    std = log_std.clamp(-20, 2).exp()
    eps = torch.randn_like(mean)
    u = mean + std * eps
    a = torch.tanh(u)
    logp = (-0.5 * eps.pow(2) - std.log() - 0.5 * torch.log(torch.tensor(2 * torch.pi))).sum(-1)
    logp = logp - torch.log(1 - a.pow(2) + 1e-6).sum(-1)
    return a, logp


class Batched:
    """All agents as ensembles; critics as one ensemble of 2M (critic j of agent m: j·M + m)."""

    def __init__(self, hidden):
        self.actor = Ensemble(M, [OBS, hidden, hidden, 2 * ACT])
        self.critic = Ensemble(2 * M, [OBS + ACT, hidden, hidden, 1])
        self.target = Ensemble(2 * M, [OBS + ACT, hidden, hidden, 1])
        self.target.load_state_dict(self.critic.state_dict())
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.log_alpha = torch.zeros(M, 1, requires_grad=True)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=LR)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=LR)
        self.opt_e = torch.optim.Adam([self.log_alpha], lr=LR)

    def q(self, net, s, a):
        x = torch.cat([s, a], dim=-1).repeat(2, 1, 1)  # (2M, B, o + a)
        q = net(x).squeeze(-1)  # (2M, B)
        return q[:M], q[M:]

    def update(self, s, a, r, s2, d):
        with torch.no_grad():
            a2, logp2 = squashed_sample(self.actor(s2))
            q1, q2 = self.q(self.target, s2, a2)
            alpha = self.log_alpha.exp()
            y = r + GAMMA * (1 - d) * (torch.min(q1, q2) - alpha * logp2)
        a_pi, logp_pi = squashed_sample(self.actor(s))
        loss_e = -(self.log_alpha * (logp_pi.detach() - ACT)).mean()
        self.opt_e.zero_grad()
        loss_e.backward()
        self.opt_e.step()
        alpha = self.log_alpha.exp().detach()
        q1, q2 = self.q(self.critic, s, a)
        loss_c = 0.5 * ((q1 - y).pow(2).mean(-1) + (q2 - y).pow(2).mean(-1)).sum()
        self.opt_c.zero_grad()
        loss_c.backward()
        self.opt_c.step()
        for p in self.critic.parameters():
            p.requires_grad_(False)
        q1, q2 = self.q(self.critic, s, a_pi)
        loss_a = (alpha * logp_pi - torch.min(q1, q2)).mean(-1).sum()
        self.opt_a.zero_grad()
        loss_a.backward()
        self.opt_a.step()
        for p in self.critic.parameters():
            p.requires_grad_(True)
        with torch.no_grad():
            tp, cp = list(self.target.parameters()), list(self.critic.parameters())
            torch._foreach_mul_(tp, 1 - TAU)
            torch._foreach_add_(tp, cp, alpha=TAU)


def mlp(sizes):
    layers = []
    for k, (i, o) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(i, o))
        if k + 2 < len(sizes):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Agent:
    """One SB3-style agent: actor, two critics, two target critics, α; SB3's update order."""

    def __init__(self, hidden):
        self.actor = mlp([OBS, hidden, hidden, 2 * ACT])
        self.critics = nn.ModuleList([mlp([OBS + ACT, hidden, hidden, 1]) for _ in range(2)])
        self.targets = nn.ModuleList([mlp([OBS + ACT, hidden, hidden, 1]) for _ in range(2)])
        self.targets.load_state_dict(self.critics.state_dict())
        for p in self.targets.parameters():
            p.requires_grad_(False)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=LR)
        self.opt_c = torch.optim.Adam(self.critics.parameters(), lr=LR)
        self.opt_e = torch.optim.Adam([self.log_alpha], lr=LR)

    def update(self, s, a, r, s2, d):
        with torch.no_grad():
            a2, logp2 = squashed_sample(self.actor(s2))
            x2 = torch.cat([s2, a2], dim=-1)
            q = torch.min(*(t(x2).squeeze(-1) for t in self.targets))
            y = r + GAMMA * (1 - d) * (q - self.log_alpha.exp() * logp2)
        a_pi, logp_pi = squashed_sample(self.actor(s))
        loss_e = -(self.log_alpha * (logp_pi.detach() - ACT)).mean()
        self.opt_e.zero_grad()
        loss_e.backward()
        self.opt_e.step()
        alpha = self.log_alpha.exp().detach()
        x = torch.cat([s, a], dim=-1)
        loss_c = 0.5 * sum((c(x).squeeze(-1) - y).pow(2).mean() for c in self.critics)
        self.opt_c.zero_grad()
        loss_c.backward()
        self.opt_c.step()
        xp = torch.cat([s, a_pi], dim=-1)
        q_pi = torch.min(*(c(xp).squeeze(-1) for c in self.critics))
        loss_a = (alpha * logp_pi - q_pi).mean()
        self.opt_a.zero_grad()
        loss_a.backward()
        self.opt_a.step()
        with torch.no_grad():
            tp, cp = list(self.targets.parameters()), list(self.critics.parameters())
            torch._foreach_mul_(tp, 1 - TAU)
            torch._foreach_add_(tp, cp, alpha=TAU)


def batch_of(batch, g):
    """A replay batch of every agent: s, a, r, s′, d, each (M, B, ·) or (M, B)."""
    return (
        torch.empty(M, batch, OBS).uniform_(-2, 2, generator=g),
        torch.empty(M, batch, ACT).uniform_(-1, 1, generator=g),
        torch.empty(M, batch).uniform_(-1, 1, generator=g),
        torch.empty(M, batch, OBS).uniform_(-2, 2, generator=g),
        torch.zeros(M, batch),
    )


def median_ms(step, min_time):
    for _ in range(5):
        step()
    samples = []
    start = time.perf_counter()
    while len(samples) < 10 or time.perf_counter() - start < min_time:
        t = time.perf_counter()
        step()
        samples.append(time.perf_counter() - t)
    return 1e3 * statistics.median(samples)


def matmul_gflops(n=2048, repeats=5):
    a, b = torch.rand(n, n), torch.rand(n, n)
    a @ b
    best = min(timed(lambda: a @ b) for _ in range(repeats))
    return 2 * n ** 3 / best / 1e9


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--min-time", type=float, default=2.0, help="seconds per case")
    p.add_argument("--quick", action="store_true", help="the quick sizes only")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    sizes = [("quick", 64, 256)] + ([] if args.quick else [("paper", 256, 1024)])
    cases = []
    for preset, hidden, batch in sizes:
        data = batch_of(batch, g)
        flops = update_flops(hidden, batch)
        ens = Batched(hidden)
        agents = [Agent(hidden) for _ in range(M)]

        def per_agent():
            for m, agent in enumerate(agents):
                agent.update(*(x[m] for x in data))

        for way, step in [("batched", lambda: ens.update(*data)), ("per-agent", per_agent)]:
            ms = median_ms(step, args.min_time)
            cases.append({
                "preset": preset, "way": way, "hidden": hidden, "batch": batch,
                "ms_per_update": ms, "gflop": flops / 1e9, "gflops": flops / 1e9 / (ms / 1e3),
            })
    print(json.dumps({
        "torch": torch.__version__, "threads": args.threads,
        "matmul_2048_gflops": matmul_gflops(), "cases": cases,
    }))


if __name__ == "__main__":
    main()
