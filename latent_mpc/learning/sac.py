"""The SAC agent, built from TorchRL parts: tanh-Gaussian actor, ``sac.critics`` Q critics (the paper's
twin), SACLoss, SoftUpdate, a FIFO replay buffer, and an observation normaliser (a TorchRL ObservationNorm).

The actor acts in the unit box [-1, 1]^n mapped affinely onto the action box (``sac.action_space =
'unit'``) or on the box itself (``'box'``, the paper's code); :meth:`SACAgent.act` and
:meth:`SACAgent.store` always speak the environment's box. Observations are stored raw and
normalised when used, either by fixed physical ranges or by running statistics. Only the learner
sees clipped and scaled rewards and the terminal flags of ``sac.terminal_reasons``. With
``sac.actor_ema`` the agent keeps a moving average of the actor's weights, :attr:`SACAgent.policy`: the
deterministic policy that is validated and saved, while the online actor explores and learns.
"""

from __future__ import annotations

import copy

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


class ObsNorm(ObservationNorm):
    """ObservationNorm with loc/scale either fixed (from physical ranges) or following running
    mean/std (Chan's parallel update); the statistics are saved with it."""

    def __init__(self, dim: int, obs_range: tuple[np.ndarray, np.ndarray] | None = None, eps: float = 1e-6):
        super().__init__(loc=torch.zeros(dim), scale=torch.ones(dim), in_keys=["observation"],
                         standard_normal=True)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(dim, dtype=torch.float64))
        self.eps, self.fixed = eps, obs_range is not None
        if obs_range is not None:  # [low, high] -> [-1, 1]
            low, high = (torch.as_tensor(np.asarray(b), dtype=torch.float32) for b in obs_range)
            self.loc.copy_((low + high) / 2)
            self.scale.copy_(torch.clamp((high - low) / 2, min=eps))

    @torch.no_grad()
    def update(self, obs: torch.Tensor) -> None:
        """Fold a batch (B, dim) of raw observations into the running statistics (no-op when fixed)."""
        if self.fixed:
            return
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
        """(obs - loc) / scale."""
        return (obs - self.loc) / self.scale


def _mlp(in_dim: int, out_dim: int, cfg: SACConfig, layer_norm: bool = False) -> MLP:
    """``cfg.layers`` hidden layers of ``cfg.hidden`` LeakyReLU units, with LayerNorm before each activation
    when ``layer_norm``."""
    norm = {"norm_class": nn.LayerNorm, "norm_kwargs": {"normalized_shape": cfg.hidden}} if layer_norm else {}
    return MLP(in_features=in_dim, out_features=out_dim, num_cells=[cfg.hidden] * cfg.layers,
               activation_class=nn.LeakyReLU, **norm)


class DeterministicPolicy(nn.Module):
    """obs -> action in the environment's box: the policy that acts in evaluation, in float64.

    The normaliser, the actor's MLP, the location of its tanh-Gaussian through TorchRL's safe tanh
    (clamped at 1 - float32 resolution), [-1, 1] mapped affinely onto the action box: what
    :meth:`SACAgent.act` computes with ``deterministic=True``, written with elementary operations in
    double precision so that another runtime (the ONNX export, ``latent_mpc.deploy``) computes the same
    actions to ~1e-14, where float32 matrix products of two libraries differ by ~1e-6 of the range and
    the MPC downstream turns that into other plans. A copy: later updates of the agent do not reach it.
    """

    def __init__(self, agent: "SACAgent"):
        super().__init__()
        layers = list(agent.policy.module[0].module[0])
        if not all(isinstance(m, (nn.Linear, nn.LeakyReLU)) for m in layers):
            raise ValueError(f"the actor's MLP has layers other than Linear and LeakyReLU: {layers}")
        self.weights = nn.ParameterList([nn.Parameter(m.weight.detach().double().T.clone(), requires_grad=False)
                                         for m in layers if isinstance(m, nn.Linear)])
        self.biases = nn.ParameterList([nn.Parameter(m.bias.detach().double().clone(), requires_grad=False)
                                        for m in layers if isinstance(m, nn.Linear)])
        slopes = {m.negative_slope for m in layers if isinstance(m, nn.LeakyReLU)}
        self.register_buffer("slope", torch.tensor(slopes.pop() if slopes else 0.0, dtype=torch.float64))
        for name in ("loc", "scale"):
            self.register_buffer(name, getattr(agent.norm, name).detach().double().clone())
        self.register_buffer("low", agent.low.double().clone())
        self.register_buffer("high", agent.high.double().clone())
        self.register_buffer("lim", torch.tensor(1.0 - torch.finfo(torch.float32).resolution, dtype=torch.float64))
        self.dim = len(agent.low)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        x = (observation - self.loc) / self.scale
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.matmul(x, w) + b
            if i < len(self.weights) - 1:
                x = torch.where(x >= 0, x, x * self.slope)  # LeakyReLU (ONNX's takes its slope as float32)
        a = torch.minimum(torch.maximum(torch.tanh(x[..., : self.dim]), -self.lim), self.lim)
        return self.low + (a + 1) * (self.high - self.low) / 2

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action(s) for raw observation(s) (..., obs_dim)."""
        return self(torch.as_tensor(np.asarray(obs), dtype=torch.float64)).numpy()


class SACAgent:
    """Networks, loss, optimisers, replay buffer and normaliser of one SAC learner."""

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray, cfg: SACConfig, seed: int,
                 obs_range: tuple[np.ndarray, np.ndarray] | None = None, lr_horizon: int = 0):
        """``obs_range``: the features' physical (low, high), needed by ``sac.obs_norm = 'fixed'`` (a
        loaded policy brings its own scales instead). ``lr_horizon``: the gradient steps over which the
        learning rate decays to ``sac.lr * sac.lr_final`` (needed to learn when ``sac.lr_final < 1``)."""
        torch.manual_seed(seed)
        self.cfg, self.obs_dim = cfg, obs_dim
        self.low = torch.as_tensor(action_low, dtype=torch.float32)
        self.high = torch.as_tensor(action_high, dtype=torch.float32)
        self.unit = cfg.action_space == "unit"
        act_dim = len(self.low)
        a_low, a_high = (-torch.ones(act_dim), torch.ones(act_dim)) if self.unit else (self.low, self.high)
        self.action_spec = Bounded(low=a_low, high=a_high, shape=(act_dim,))
        actor_net = nn.Sequential(_mlp(obs_dim, 2 * act_dim, cfg), NormalParamExtractor())
        actor_mod = TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"])
        self.actor = ProbabilisticActor(actor_mod, in_keys=["loc", "scale"], spec=self.action_spec,
                                        distribution_class=TanhNormal,
                                        distribution_kwargs={"low": a_low, "high": a_high},
                                        return_log_prob=False, default_interaction_type=ExplorationType.RANDOM)
        # the averaged actor (a copy: no draw from the RNG, so the learner's run is the same with or without it)
        self.policy = copy.deepcopy(self.actor).requires_grad_(False) if cfg.actor_ema else self.actor
        # (average, online) parameter lists for the in-place update; load_state_dict copies into the same tensors
        self._averaged = (list(self.policy.parameters()), list(self.actor.parameters())) if cfg.actor_ema else None
        q_net = _mlp(obs_dim + act_dim, 1, cfg, layer_norm=cfg.critic_norm == "layer")
        self.qvalue = ValueOperator(q_net, in_keys=["observation", "action"])
        if cfg.obs_norm == "fixed" and obs_range is None:
            obs_range = (np.full(obs_dim, -1.0), np.ones(obs_dim))  # identity until a policy's scales are loaded
        self.norm = ObsNorm(obs_dim, obs_range if cfg.obs_norm == "fixed" else None)
        self.loss = SACLoss(self.actor, self.qvalue, num_qvalue_nets=cfg.critics, loss_function="l2",
                            alpha_init=cfg.alpha_init, min_alpha=cfg.alpha_min or None,
                            action_spec=self.action_spec, delay_qvalue=True)
        self.every = cfg.decision_every  # env steps per decision
        self.loss.make_value_estimator(gamma=cfg.gamma ** self.every)  # one transition per decision
        self.target_update = SoftUpdate(self.loss, tau=cfg.tau)
        # fused Adam: one kernel per optimiser step instead of a loop over the parameters
        self.opt_actor = torch.optim.Adam(self.loss.actor_network_params.flatten_keys().values(), lr=cfg.lr, fused=True)
        self.opt_q = torch.optim.Adam(self.loss.qvalue_network_params.flatten_keys().values(), lr=cfg.lr, fused=True)
        self.opt_alpha = torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr, fused=True)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), sampler=RandomSampler(),
                                             batch_size=cfg.batch_size)
        self.updates, self.lr_horizon = 0, lr_horizon

    # ------------------------------------------------------------------------------- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Action(s) for raw observation(s) (..., obs_dim): the mode of :attr:`policy` when deterministic, a
        sample of the online actor otherwise."""
        o = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        td = TensorDict({"observation": self.norm.normalize(o)}, batch_size=o.shape[:-1])
        kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        with set_exploration_type(kind):
            a = (self.policy if deterministic else self.actor)(td)["action"]
        return (self.low + (a + 1) * (self.high - self.low) / 2).numpy() if self.unit else a.numpy()

    def _to_actor(self, action: torch.Tensor) -> torch.Tensor:
        """An environment-box action in the actor's space (the unit box, clipped, or the box itself)."""
        if not self.unit:
            return action
        return (2 * (action - self.low) / (self.high - self.low) - 1).clamp(-1.0, 1.0)

    # ------------------------------------------------------------------------------ learning

    def store(self, obs, action, reward, next_obs, terminal) -> None:
        """Add transitions (arrays with a leading batch dim, actions in the environment's box); the
        learner's reward clip and scale apply here."""
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32).reshape(-1, self.obs_dim)
        n = obs_t.shape[0]
        r = torch.as_tensor(np.asarray(reward), dtype=torch.float32).reshape(n, 1)
        r = r.clamp(min=self.cfg.reward_clip) * self.cfg.reward_scale
        term = torch.as_tensor(np.asarray(terminal), dtype=torch.bool).reshape(n, 1)
        td = TensorDict({
            "observation": obs_t,
            "action": self._to_actor(torch.as_tensor(np.asarray(action), dtype=torch.float32).reshape(n, -1)),
            "next": {"observation": torch.as_tensor(np.asarray(next_obs), dtype=torch.float32).reshape(n, -1),
                     "reward": r, "done": term, "terminated": term},
        }, batch_size=[n])
        self.buffer.extend(td)
        self.norm.update(obs_t)

    def update(self, steps: int) -> dict[str, float]:
        """``steps`` gradient steps on uniformly sampled minibatches; returns the last losses and alpha."""
        out: dict[str, float] = {}
        decays = self.cfg.lr_final < 1
        if decays and steps and self.lr_horizon < 1:
            raise ValueError("sac.lr_final < 1 needs the learner's lr_horizon (its run's gradient steps)")
        for _ in range(steps):
            if decays:  # a function of the update count alone, so a resume continues the schedule exactly
                self._set_lr(self.learning_rate())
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
            if self._averaged:  # policy <- policy + rate * (actor - policy)
                torch._foreach_lerp_(*self._averaged, self.cfg.actor_ema)
            self.updates += 1
        if steps:
            out = {k: float(losses[src].detach()) for k, src in (("loss_q", "loss_qvalue"), ("loss_actor", "loss_actor"),
                   ("loss_alpha", "loss_alpha"), ("alpha", "alpha"), ("entropy", "entropy"))}
            out["lr"] = self.opt_actor.param_groups[0]["lr"]
        return out

    def learning_rate(self) -> float:
        """The learning rate of the next gradient step: ``sac.lr`` decayed linearly to ``sac.lr *
        sac.lr_final`` over ``lr_horizon`` steps, then held there."""
        if self.cfg.lr_final == 1:
            return self.cfg.lr
        return self.cfg.lr * (1 - (1 - self.cfg.lr_final) * min(self.updates / self.lr_horizon, 1.0))

    def _set_lr(self, lr: float) -> None:
        for opt in (self.opt_q, self.opt_actor, self.opt_alpha):
            for group in opt.param_groups:
                group["lr"] = lr

    # ------------------------------------------------------------------------------- state

    def state(self) -> dict[str, dict]:
        """Everything needed to continue learning, one entry per checkpoint file."""
        ema = {"ema": self.policy.state_dict()} if self.policy is not self.actor else {}
        return {"policy": {"actor": self.actor.state_dict(), "norm": self.norm.state_dict(), **ema},
                "critics": {"loss": self.loss.state_dict(), "updates": self.updates},
                "optimisers": {"actor": self.opt_actor.state_dict(), "q": self.opt_q.state_dict(),
                               "alpha": self.opt_alpha.state_dict()},
                "buffer": {"data": self.buffer.storage[: len(self.buffer)].clone() if len(self.buffer) else None,
                           "cursor": self.buffer.writer.state_dict()["_cursor"]}}

    def load_state(self, state: dict[str, dict]) -> None:
        """Inverse of :meth:`state`. The optimiser moments are copied: Adam would otherwise adopt the very
        tensors of ``state`` (of another live learner, or of the caller)."""
        self.actor.load_state_dict(state["policy"]["actor"])
        if self.policy is not self.actor:
            self.policy.load_state_dict(state["policy"]["ema"])
        self.norm.load_state_dict(state["policy"]["norm"])
        self.loss.load_state_dict(state["critics"]["loss"])
        self.updates = int(state["critics"]["updates"])
        self.opt_actor.load_state_dict(copy.deepcopy(state["optimisers"]["actor"]))
        self.opt_q.load_state_dict(copy.deepcopy(state["optimisers"]["q"]))
        self.opt_alpha.load_state_dict(copy.deepcopy(state["optimisers"]["alpha"]))
        self.buffer.empty()
        if state["buffer"]["data"] is not None:  # only the filled part is saved, in storage order
            self.buffer.extend(state["buffer"]["data"])
        self.buffer.writer.load_state_dict({"_cursor": state["buffer"]["cursor"]})

