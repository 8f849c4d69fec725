"""SAC gradient updates/s, measured in one run at the learner's thread count (``train.threads``): the
update ``train`` runs (the agent's own SAC loss over TorchRL's replay buffer), the update it ran before
0.3 (TorchRL's SACLoss + SoftUpdate + three Adams on the same networks and buffer), a hand-written SAC
update with the same networks, batch and optimisers (issue 45's baseline), the leanest eager update of
the same maths on preloaded tensors, and the GEMM floor: the matrix products one SAC update cannot
avoid, alone (no elementwise op, no optimiser, no Python).

Run: ``.venv/bin/python benchmarks/sac_updates.py [--updates 300] [--repeats 5] [--threads 1]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from torchrl.objectives import SoftUpdate

from latent_mpc.config import MPCConfig, SACConfig, TrainConfig, make_config
from latent_mpc.harness.train import updates_due
from latent_mpc.learning.sac import SACAgent, torchrl_reference

OBS, ACT = 77, 8


def torchrl_agent(cfg: SACConfig) -> SACAgent:
    low, high = (np.array(b) for b in MPCConfig().ranges.low_high())
    agent = SACAgent(OBS, low, high, cfg, seed=0, lr_horizon=updates_due(cfg, TrainConfig().total_steps))
    rng = np.random.default_rng(0)
    n = 5000
    agent.store(rng.normal(size=(n, OBS)), rng.uniform(low, high, size=(n, ACT)), rng.normal(size=n),
                rng.normal(size=(n, OBS)), rng.random(n) < 0.02)
    return agent


class TorchRLUpdate:
    """The update ``train`` ran before 0.3: TorchRL's SACLoss, SoftUpdate and three fused Adams over an
    agent's actor and (copies of) its critics, sampling the agent's replay buffer."""

    def __init__(self, cfg: SACConfig):
        self.agent = torchrl_agent(cfg)
        self.loss = torchrl_reference(self.agent)
        self.target = SoftUpdate(self.loss, tau=cfg.tau)
        self.opts = [torch.optim.Adam(params, lr=cfg.lr, fused=True) for params in (
            list(self.loss.actor_network_params.flatten_keys().values()),
            list(self.loss.qvalue_network_params.flatten_keys().values()), [self.loss.log_alpha])]

    def update(self, n: int) -> None:
        norm = self.agent.norm.normalize
        for _ in range(n):
            batch = self.agent.buffer.sample()
            batch.set("observation", norm(batch["observation"]))
            batch.set(("next", "observation"), norm(batch["next", "observation"]))
            losses = self.loss(batch)
            for opt in self.opts:
                opt.zero_grad()
            (losses["loss_qvalue"] + losses["loss_actor"] + losses["loss_alpha"]).backward()
            for opt in self.opts:
                opt.step()
            self.target.step()


def replay(n: int = 5000) -> list[torch.Tensor]:
    """Preloaded (obs, action, reward, next obs, done) the hand-written updates sample from."""
    return [torch.randn(n, OBS), torch.rand(n, ACT) * 2 - 1, torch.randn(n, 1), torch.randn(n, OBS),
            (torch.rand(n, 1) < 0.02).float()]


def minibatch(data: list[torch.Tensor], batch_size: int) -> list[torch.Tensor]:
    """A uniformly sampled minibatch (obs, action, reward, next obs, done) of ``replay()``'s tensors."""
    idx = torch.randint(0, data[0].shape[0], (batch_size,))
    return [x[idx] for x in data]


def tanh_gaussian(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A reparameterised tanh-Gaussian sample and its log-probability from the actor's (mu, log std)."""
    mu, log_std = out.chunk(2, -1)
    std = log_std.clamp(-5, 2).exp()
    u = mu + std * torch.randn_like(mu)
    a = torch.tanh(u)
    logp = (-0.5 * ((u - mu) / std) ** 2 - std.log() - 0.9189385).sum(-1, keepdim=True)
    return a, logp - torch.log(1 - a.pow(2) + 1e-6).sum(-1, keepdim=True)


class HandSAC:
    """Minimal SAC update (twin Q, tanh-Gaussian, auto alpha) on preloaded tensors."""

    def __init__(self, cfg: SACConfig):
        h = cfg.hidden

        def mlp(i, o):
            return nn.Sequential(nn.Linear(i, h), nn.LeakyReLU(), nn.Linear(h, h), nn.LeakyReLU(), nn.Linear(h, o))

        self.actor, self.q1, self.q2 = mlp(OBS, 2 * ACT), mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
        self.t1, self.t2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
        self.t1.load_state_dict(self.q1.state_dict())
        self.t2.load_state_dict(self.q2.state_dict())
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.oa = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.oq = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()), lr=cfg.lr)
        self.oal = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.cfg = cfg
        self.data = replay()

    def sample_action(self, o):
        return tanh_gaussian(self.actor(o))

    def update(self):
        o, a, r, o2, d = minibatch(self.data, self.cfg.batch_size)
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            a2, lp2 = self.sample_action(o2)
            x2 = torch.cat([o2, a2], -1)
            y = r + self.cfg.gamma * (1 - d) * (torch.min(self.t1(x2), self.t2(x2)) - alpha * lp2)
        x = torch.cat([o, a], -1)
        lq = ((self.q1(x) - y) ** 2).mean() + ((self.q2(x) - y) ** 2).mean()
        self.oq.zero_grad()
        lq.backward()
        self.oq.step()
        an, lp = self.sample_action(o)
        xn = torch.cat([o, an], -1)
        la = (alpha * lp - torch.min(self.q1(xn), self.q2(xn))).mean()
        self.oa.zero_grad()
        la.backward()
        self.oa.step()
        lal = -(self.log_alpha * (lp.detach() - ACT)).mean()
        self.oal.zero_grad()
        lal.backward()
        self.oal.step()
        with torch.no_grad():
            for t, q in ((self.t1, self.q1), (self.t2, self.q2)):
                for pt, pq in zip(t.parameters(), q.parameters()):
                    pt.lerp_(pq, self.cfg.tau)


class LeanSAC:
    """HandSAC's maths with eager PyTorch's overhead cut: both critics (and both targets) as one stacked
    network evaluated by batched products, one backward for the three losses (the actor's critics
    detached), one fused Adam over every parameter, a foreach soft update."""

    def __init__(self, cfg: SACConfig):
        h = cfg.hidden
        self.cfg = cfg
        self.actor = [p for i, o in ((OBS, h), (h, h), (h, 2 * ACT)) for p in self._layer(i, o, ())]
        self.q = [p for i, o in ((OBS + ACT, h), (h, h), (h, 1)) for p in self._layer(i, o, (2,))]
        self.tq = [p.detach().clone() for p in self.q]
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.opt = torch.optim.Adam([*self.actor, *self.q, self.log_alpha], lr=cfg.lr, fused=True)
        self.data = replay()

    @staticmethod
    def _layer(i: int, o: int, stack: tuple[int, ...]) -> list[torch.Tensor]:
        k = i ** -0.5  # nn.Linear's initialisation range
        w = (torch.rand(*stack, i, o) * 2 - 1) * k
        b = (torch.rand(*stack, *((1,) if stack else ()), o) * 2 - 1) * k
        return [w.requires_grad_(), b.requires_grad_()]

    def pi(self, o: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        w0, b0, w1, b1, w2, b2 = self.actor
        x = nn.functional.leaky_relu(torch.addmm(b0, o, w0))
        x = nn.functional.leaky_relu(torch.addmm(b1, x, w1))
        return tanh_gaussian(torch.addmm(b2, x, w2))

    @staticmethod
    def qs(p: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Both critics' values (2, b, 1) of the inputs x (b, i)."""
        w0, b0, w1, b1, w2, b2 = p
        x = nn.functional.leaky_relu(torch.baddbmm(b0, x.expand(2, *x.shape), w0))
        x = nn.functional.leaky_relu(torch.baddbmm(b1, x, w1))
        return torch.baddbmm(b2, x, w2)

    def update(self):
        o, a, r, o2, d = minibatch(self.data, self.cfg.batch_size)
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            a2, lp2 = self.pi(o2)
            y = r + self.cfg.gamma * (1 - d) * (self.qs(self.tq, torch.cat([o2, a2], -1)).amin(0) - alpha * lp2)
        lq = ((self.qs(self.q, torch.cat([o, a], -1)) - y) ** 2).mean((1, 2)).sum()
        an, lp = self.pi(o)
        la = (alpha * lp - self.qs([p.detach() for p in self.q], torch.cat([o, an], -1)).amin(0)).mean()
        lal = -(self.log_alpha * (lp.detach() - ACT)).mean()
        self.opt.zero_grad()
        (lq + la + lal).backward()
        self.opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.tq, self.q, self.cfg.tau)


def update_gemms(cfg: SACConfig) -> list[tuple[int, int, int]]:
    """(m, k, n) of every matrix product an SAC update needs at least, for batch b and 2-hidden-layer MLPs.

    A linear layer x (b, i) -> (b, o) costs (b, i, o) forward, (i, b, o) for its weight's gradient and
    (b, o, i) for its input's gradient. Per update: the target (actor on o', both target critics),
    the critic step (both critics forward, weight gradients, input gradients past the first layer) and
    the actor step (actor forward, both critics forward and input gradients to the action, actor
    weight gradients and input gradients past its first layer); the target critics' soft update and
    Adam are elementwise.
    """
    b, h = cfg.batch_size, cfg.hidden
    actor = [(OBS, h), (h, h), (h, 2 * ACT)]
    critic = [(OBS + ACT, h), (h, h), (h, 1)]

    def fwd(net):
        return [(b, i, o) for i, o in net]

    def wgrad(net):
        return [(i, b, o) for i, o in net]

    def igrad(net, first=False):
        return [(b, o, i) for i, o in (net if first else net[1:])]

    target = fwd(actor) + 2 * fwd(critic)
    critic_step = 2 * (fwd(critic) + wgrad(critic) + igrad(critic))
    actor_step = fwd(actor) + 2 * (fwd(critic) + igrad(critic, first=True)) + wgrad(actor) + igrad(actor)
    return target + critic_step + actor_step


def gemm_floor(shapes: list[tuple[int, int, int]]):
    """A callable running n updates' worth of the products ``shapes`` on preallocated fp32 tensors."""
    ops = [(torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)) for m, k, n in shapes]

    def run(n: int) -> None:
        for _ in range(n):
            for a, b, out in ops:
                torch.mm(a, b, out=out)

    return run


def rate(fn, n: int) -> float:
    t = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=TrainConfig().threads, help="torch threads (train's default)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = make_config({}, train=True).sac  # ours' learner as it trains (its training preset)
    agent, before, hand, lean = torchrl_agent(cfg), TorchRLUpdate(cfg), HandSAC(cfg), LeanSAC(cfg)
    shapes = update_gemms(cfg)
    floor, flops = gemm_floor(shapes), sum(2 * m * k * n for m, k, n in shapes)
    paths = {"train's update (own SAC loss, TorchRL replay buffer)": agent.update,
             "before 0.3: TorchRL SACLoss + SoftUpdate": before.update,
             "hand-written (the baseline)": lambda n: [hand.update() for _ in range(n)],
             "leanest eager (preloaded tensors, no buffer or normaliser)": lambda n: [lean.update() for _ in range(n)],
             f"GEMM floor ({len(shapes)} fp32 products, {flops / 1e6:.0f} MFLOP per update)": floor}
    for fn in paths.values():
        fn(20)
    rates: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(args.repeats):  # interleaved, so that a slow spell of the machine hits every path
        for name, fn in paths.items():
            rates[name].append(rate(fn, args.updates))
    base = np.median(rates["hand-written (the baseline)"])
    print(f"SAC updates/s (batch {cfg.batch_size}, {cfg.layers}x{cfg.hidden} nets, {cfg.critics} critics, "
          f"{args.threads} thread(s)), {args.repeats} x {args.updates} updates")
    print("| path | median | p5 (slow end) | / hand-written |\n|---|---|---|---|")
    for name, r in rates.items():
        print(f"| {name} | {np.median(r):.1f} | {np.percentile(r, 5):.1f} | {np.median(r) / base:.2f}x |")
    print(f"train's update / hand-written = {np.median(rates[next(iter(paths))]) / base:.2f}x (issue 45's target: "
          f">= 1.5x); / the update before 0.3 = {np.median(rates[next(iter(paths))]) / np.median(rates[list(paths)[1]]):.2f}x")
    print(f"the hand-written update runs at {base * flops / 1e9:.0f} GFLOP/s, the GEMM floor at "
          f"{np.median(rates[list(paths)[-1]]) * flops / 1e9:.0f}")


if __name__ == "__main__":
    main()
