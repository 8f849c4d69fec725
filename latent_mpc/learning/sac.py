"""The SAC agent, built from TorchRL parts: tanh-Gaussian actor, twin Q critics, SACLoss, SoftUpdate,
a FIFO replay buffer, and a running z-score observation normaliser (a TorchRL ObservationNorm).

Observations are stored raw and normalised with the current statistics when used, so the buffer
never mixes two normalisations. Only the learner sees clipped rewards and collision-only terminals.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs.transforms import ObservationNorm
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from latent_mpc.config import SACConfig


class RunningNorm(ObservationNorm):
    """ObservationNorm whose loc/scale follow running mean/std (Chan's parallel update), saved with it."""

    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__(loc=torch.zeros(dim), scale=torch.ones(dim), in_keys=["observation"],
                         standard_normal=True)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(dim, dtype=torch.float64))
        self.eps = eps

    @torch.no_grad()
    def update(self, obs: torch.Tensor) -> None:
        """Fold a batch (B, dim) of raw observations into the statistics."""
        x = obs.reshape(-1, self.mean.numel()).to(torch.float64)
        n, mean_b = x.shape[0], x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        total = self.count + n
        delta = mean_b - self.mean
        self.mean += delta * n / total
        self.m2 += m2_b + delta**2 * self.count * n / total
        self.count.copy_(total)
        std = torch.sqrt(self.m2 / torch.clamp(self.count - 1, min=1.0))
        self.loc.copy_(self.mean.to(self.loc.dtype))
        self.scale.copy_(torch.clamp(std, min=self.eps).to(self.scale.dtype))

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """(obs - mean) / std with the current statistics."""
        return (obs - self.loc) / self.scale


def _mlp(in_dim: int, out_dim: int, cfg: SACConfig) -> MLP:
    return MLP(in_features=in_dim, out_features=out_dim, num_cells=[cfg.hidden] * cfg.layers,
               activation_class=nn.LeakyReLU)


class SACAgent:
    """Networks, loss, optimisers, replay buffer and normaliser of one SAC learner."""

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray, cfg: SACConfig, seed: int):
        torch.manual_seed(seed)
        self.cfg, self.obs_dim = cfg, obs_dim
        self.low = torch.as_tensor(action_low, dtype=torch.float32)
        self.high = torch.as_tensor(action_high, dtype=torch.float32)
        act_dim = len(self.low)
        self.action_spec = Bounded(low=self.low, high=self.high, shape=(act_dim,))
        actor_net = nn.Sequential(_mlp(obs_dim, 2 * act_dim, cfg), NormalParamExtractor())
        actor_mod = TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"])
        self.actor = ProbabilisticActor(actor_mod, in_keys=["loc", "scale"], spec=self.action_spec,
                                        distribution_class=TanhNormal,
                                        distribution_kwargs={"low": self.low, "high": self.high},
                                        return_log_prob=False, default_interaction_type=ExplorationType.RANDOM)
        q_net = _mlp(obs_dim + act_dim, 1, cfg)
        self.qvalue = ValueOperator(q_net, in_keys=["observation", "action"])
        self.norm = RunningNorm(obs_dim)
        self.loss = SACLoss(self.actor, self.qvalue, num_qvalue_nets=2, loss_function="l2",
                            alpha_init=cfg.alpha_init, action_spec=self.action_spec, delay_qvalue=True)
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.target_update = SoftUpdate(self.loss, tau=cfg.tau)
        self.opt_actor = torch.optim.Adam(self.loss.actor_network_params.flatten_keys().values(), lr=cfg.lr)
        self.opt_q = torch.optim.Adam(self.loss.qvalue_network_params.flatten_keys().values(), lr=cfg.lr)
        self.opt_alpha = torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), sampler=RandomSampler(),
                                             batch_size=cfg.batch_size)
        self.updates = 0

    # ------------------------------------------------------------------------------- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Action(s) for raw observation(s) (..., obs_dim); the mode of the policy when deterministic."""
        o = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        td = TensorDict({"observation": self.norm.normalize(o)}, batch_size=o.shape[:-1])
        kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        with set_exploration_type(kind):
            return self.actor(td)["action"].numpy()

    # ------------------------------------------------------------------------------ learning

    def store(self, obs, action, reward, next_obs, terminal) -> None:
        """Add transitions (arrays with a leading batch dim); the learner's reward clip applies here."""
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32).reshape(-1, self.obs_dim)
        n = obs_t.shape[0]
        r = torch.as_tensor(np.asarray(reward), dtype=torch.float32).reshape(n, 1).clamp(min=self.cfg.reward_clip)
        term = torch.as_tensor(np.asarray(terminal), dtype=torch.bool).reshape(n, 1)
        td = TensorDict({
            "observation": obs_t,
            "action": torch.as_tensor(np.asarray(action), dtype=torch.float32).reshape(n, -1),
            "next": {"observation": torch.as_tensor(np.asarray(next_obs), dtype=torch.float32).reshape(n, -1),
                     "reward": r, "done": term, "terminated": term},
        }, batch_size=[n])
        self.buffer.extend(td)
        self.norm.update(obs_t)

    def update(self, steps: int) -> dict[str, float]:
        """``steps`` gradient steps on uniformly sampled minibatches; returns the last losses and alpha."""
        out: dict[str, float] = {}
        for _ in range(steps):
            batch = self.buffer.sample()
            batch.set("observation", self.norm.normalize(batch["observation"]))
            batch.set(("next", "observation"), self.norm.normalize(batch["next", "observation"]))
            losses = self.loss(batch)
            # SACLoss detaches the critics inside the actor loss, so one backward serves all three
            total = losses["loss_qvalue"] + losses["loss_actor"] + losses["loss_alpha"]
            for opt in (self.opt_q, self.opt_actor, self.opt_alpha):
                opt.zero_grad()
            total.backward()
            for opt in (self.opt_q, self.opt_actor, self.opt_alpha):
                opt.step()
            self.target_update.step()
            self.updates += 1
        if steps:
            out = {k: float(losses[src].detach()) for k, src in (("loss_q", "loss_qvalue"), ("loss_actor", "loss_actor"),
                   ("loss_alpha", "loss_alpha"), ("alpha", "alpha"), ("entropy", "entropy"))}
        return out

    # ------------------------------------------------------------------------------- state

    def state(self) -> dict[str, dict]:
        """Everything needed to continue learning, one entry per checkpoint file."""
        return {"policy": {"actor": self.actor.state_dict(), "norm": self.norm.state_dict()},
                "critics": {"loss": self.loss.state_dict(), "updates": self.updates},
                "optimisers": {"actor": self.opt_actor.state_dict(), "q": self.opt_q.state_dict(),
                               "alpha": self.opt_alpha.state_dict()},
                "buffer": {"data": self.buffer.storage[: len(self.buffer)].clone() if len(self.buffer) else None,
                           "cursor": self.buffer._writer._cursor}}

    def load_state(self, state: dict[str, dict]) -> None:
        """Inverse of :meth:`state`."""
        self.actor.load_state_dict(state["policy"]["actor"])
        self.norm.load_state_dict(state["policy"]["norm"])
        self.loss.load_state_dict(state["critics"]["loss"])
        self.updates = int(state["critics"]["updates"])
        self.opt_actor.load_state_dict(state["optimisers"]["actor"])
        self.opt_q.load_state_dict(state["optimisers"]["q"])
        self.opt_alpha.load_state_dict(state["optimisers"]["alpha"])
        self.buffer.empty()
        if state["buffer"]["data"] is not None:  # only the filled part is saved, in storage order
            self.buffer.extend(state["buffer"]["data"])
        self.buffer._writer._cursor = state["buffer"]["cursor"]

