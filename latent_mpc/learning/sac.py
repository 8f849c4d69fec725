"""The SAC agent: a TorchRL tanh-Gaussian actor, ``sac.critics`` Q critics (the paper's twin) stacked into
one network, its own SAC loss (the losses and gradients of TorchRL's ``SACLoss``, tested on the same
batch, at 1.5x its rate), TorchRL's FIFO replay buffer and an observation normaliser (a TorchRL
ObservationNorm).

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
import math

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs.transforms import ObservationNorm
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.modules.distributions.utils import safetanh_noeps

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


class Critics(nn.Module):
    """``n`` Q networks of one shape as stacked parameters (``n`` x TorchRL's MLP of ``_mlp``: Linear,
    optional LayerNorm, LeakyReLU), evaluated together by batched matrix products. Each critic is
    initialised as ``nn.Linear`` initialises its layers, independently of the others.

    Q(s, a) is ``rest(first(s), a)``: the observation's share of the first layer, ``first(s)``, is
    computed once per minibatch and shared by the critics' step and the actor's (detached there), and the
    actor's gradient then passes through the action's columns only.
    """

    def __init__(self, n: int, obs_dim: int, act_dim: int, cfg: SACConfig, layer_norm: bool = False):
        super().__init__()
        dims = [obs_dim + act_dim] + [cfg.hidden] * cfg.layers + [1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for i, o in zip(dims[:-1], dims[1:]):
            bound = i ** -0.5  # nn.Linear's kaiming_uniform(a=sqrt(5)) and bias ranges
            self.weights.append(nn.Parameter(torch.empty(n, i, o).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, o).uniform_(-bound, bound)))
        hidden = len(dims) - 2
        self.gains = nn.ParameterList([nn.Parameter(torch.ones(n, 1, cfg.hidden)) for _ in range(hidden * layer_norm)])
        self.shifts = nn.ParameterList([nn.Parameter(torch.zeros(n, 1, cfg.hidden))
                                        for _ in range(hidden * layer_norm)])
        self.n, self.obs_dim, self.hidden = n, obs_dim, cfg.hidden

    def split(self, params: list[torch.Tensor] | None = None) -> tuple[list[torch.Tensor], ...]:
        """(weights, biases, gains, shifts) of ``params`` (as :meth:`parameters` orders them; default: own)."""
        p = list(self.parameters()) if params is None else params
        k, m = len(self.weights), len(self.gains)
        return p[:k], p[k:2 * k], p[2 * k:2 * k + m], p[2 * k + m:]

    def first(self, obs: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The observations' (B, obs_dim) share of the first layer, bias included: (n, B, hidden)."""
        weights, biases, _, _ = self.split(params)
        return torch.baddbmm(biases[0], obs.expand(self.n, *obs.shape), weights[0][:, : self.obs_dim])

    def rest(self, first: torch.Tensor, action: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The critics' values (n, B, 1) from :meth:`first` and the actions (B, act_dim)."""
        weights, biases, gains, shifts = self.split(params)
        x = torch.baddbmm(first, action.expand(self.n, *action.shape), weights[0][:, self.obs_dim:])
        for i in range(len(weights) - 1):
            if i:
                x = torch.baddbmm(biases[i], x, weights[i])
            if gains:
                x = nn.functional.layer_norm(x, (self.hidden,)) * gains[i] + shifts[i]
            x = nn.functional.leaky_relu(x)
        # the (h -> 1) output as a product and a sum: a batched product with one column is ~10x slower here
        return (x * weights[-1].transpose(1, 2)).sum(-1, keepdim=True) + biases[-1]

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q(s, a) of every critic: (n, B, 1)."""
        return self.rest(self.first(obs), action)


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
        if cfg.obs_norm == "fixed" and obs_range is None:
            obs_range = (np.full(obs_dim, -1.0), np.ones(obs_dim))  # identity until a policy's scales are loaded
        self.norm = ObsNorm(obs_dim, obs_range if cfg.obs_norm == "fixed" else None)
        self.critics = Critics(cfg.critics, obs_dim, act_dim, cfg, layer_norm=cfg.critic_norm == "layer")
        self.target = copy.deepcopy(self.critics).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(cfg.alpha_init))))
        self.min_log_alpha = float(np.log(cfg.alpha_min)) if cfg.alpha_min else None
        self.target_entropy = -float(act_dim)  # SACLoss's default: -dim(action)
        self.every = cfg.decision_every  # env steps per decision
        self.gamma = cfg.gamma ** self.every  # one transition per decision
        self._actor_net = actor_net  # (MLP, NormalParamExtractor): the actor's parameters, called directly
        self._box = None if self.unit else ((a_high + a_low) / 2, (a_high - a_low) / 2)  # the actor's affine map
        # (target, critics) parameter lists for the soft update; load_state_dict copies into the same tensors
        self._soft = (list(self.target.parameters()), list(self.critics.parameters()))
        # one fused Adam (one kernel per step) over the actor, the critics and the temperature: the three
        # losses touch disjoint parameters, so this is the three optimisers of SACLoss's recipe in one
        self.opt = torch.optim.Adam([*self.actor.parameters(), *self.critics.parameters(), self.log_alpha],
                                    lr=cfg.lr, fused=True)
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

    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action of the online actor in its space and its log-probability (B,): TorchRL's
        ``TanhNormal(loc, scale, low, high).rsample_and_log_prob()`` (safe tanh, then the box's affine map),
        written out (the same numbers: tested against SACLoss; 2.5x faster than building the distribution)."""
        loc, scale = self._actor_net(obs)
        u = loc + torch.randn_like(loc) * scale
        a = safetanh_noeps(u)
        ladj = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))  # d tanh / du, in logs
        if self._box is not None:
            mid, half = self._box
            a, ladj = mid + half * a, ladj + half.log()
        logp = (-((u - loc) ** 2) / (2 * scale ** 2) - scale.log() - math.log(math.sqrt(2 * math.pi))).sum(-1)
        return a, logp - ladj.sum(-1)

    def alpha(self) -> torch.Tensor:
        """The temperature exp(log alpha), its floor applied to log alpha in place (as SACLoss does)."""
        if self.min_log_alpha is not None:
            self.log_alpha.data.clamp_(min=self.min_log_alpha)
        return self.log_alpha.detach().exp()

    def losses(self, obs, action, reward, next_obs, terminal) -> dict[str, torch.Tensor]:
        """SAC's losses on one normalised minibatch, as TorchRL's ``SACLoss`` (v2, delayed critics, l2, TD(0))
        computes them: the critics regress on r + gamma^k (1 - terminal) (min_i Q'_i(s', a') - alpha log pi(a'|s'));
        the actor minimises alpha log pi(a|s) - min_i Q_i(s, a) through detached critics; the temperature
        follows -log alpha (log pi + target entropy). ``reward`` and ``terminal`` are (B, 1)."""
        alpha = self.alpha()
        with torch.no_grad():
            a2, logp2 = self._sample(next_obs)
            v2 = (self.target(next_obs, a2) - alpha * logp2.unsqueeze(-1)).amin(0)
            y = reward + self.gamma * (~terminal) * v2
        first = self.critics.first(obs)
        loss_q = ((self.critics.rest(first, action) - y) ** 2).sum(0).mean()
        a, logp = self._sample(obs)
        qa = self.critics.rest(first.detach(), a, [p.detach() for p in self.critics.parameters()])
        loss_actor = (alpha * logp - qa.amin(0).squeeze(-1)).mean()
        loss_alpha = (-self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        return {"loss_q": loss_q, "loss_actor": loss_actor, "loss_alpha": loss_alpha, "alpha": alpha,
                "entropy": -logp.detach().mean()}

    def update(self, steps: int) -> dict[str, float]:
        """``steps`` gradient steps on uniformly sampled minibatches; returns the last losses and alpha."""
        out: dict[str, float] = {}
        decays = self.cfg.lr_final < 1
        if decays and steps and self.lr_horizon < 1:
            raise ValueError("sac.lr_final < 1 needs the learner's lr_horizon (its run's gradient steps)")
        for _ in range(steps):
            if decays:  # a function of the update count alone, so a resume continues the schedule exactly
                self._set_lr(self.learning_rate())
            b = self.buffer.sample()
            losses = self.losses(self.norm.normalize(b["observation"]), b["action"], b["next", "reward"],
                                 self.norm.normalize(b["next", "observation"]), b["next", "terminated"])
            self.opt.zero_grad()
            (losses["loss_q"] + losses["loss_actor"] + losses["loss_alpha"]).backward()  # disjoint parameters
            self.opt.step()
            with torch.no_grad():  # target <- target + tau * (critics - target)
                torch._foreach_lerp_(*self._soft, self.cfg.tau)
            if self._averaged:  # policy <- policy + rate * (actor - policy)
                torch._foreach_lerp_(*self._averaged, self.cfg.actor_ema)
            self.updates += 1
        if steps:
            out = {k: float(v.detach()) for k, v in losses.items()}
            out["lr"] = self.opt.param_groups[0]["lr"]
        return out

    def learning_rate(self) -> float:
        """The learning rate of the next gradient step: ``sac.lr`` decayed linearly to ``sac.lr *
        sac.lr_final`` over ``lr_horizon`` steps, then held there."""
        if self.cfg.lr_final == 1:
            return self.cfg.lr
        return self.cfg.lr * (1 - (1 - self.cfg.lr_final) * min(self.updates / self.lr_horizon, 1.0))

    def _set_lr(self, lr: float) -> None:
        for group in self.opt.param_groups:
            group["lr"] = lr

    # ------------------------------------------------------------------------------- state

    def state(self) -> dict[str, dict]:
        """Everything needed to continue learning, one entry per checkpoint file."""
        ema = {"ema": self.policy.state_dict()} if self.policy is not self.actor else {}
        return {"policy": {"actor": self.actor.state_dict(), "norm": self.norm.state_dict(), **ema},
                "critics": {"critics": self.critics.state_dict(), "target": self.target.state_dict(),
                            "log_alpha": self.log_alpha.detach().clone(), "updates": self.updates},
                "optimisers": {"adam": self.opt.state_dict()},
                "buffer": {"data": self.buffer.storage[: len(self.buffer)].clone() if len(self.buffer) else None,
                           "cursor": self.buffer.writer.state_dict()["_cursor"]}}

    def load_state(self, state: dict[str, dict]) -> None:
        """Inverse of :meth:`state`. The optimiser moments are copied: Adam would otherwise adopt the very
        tensors of ``state`` (of another live learner, or of the caller). A checkpoint of the TorchRL-SACLoss
        learner (latent-mpc < 0.3) is refused: its critics and optimisers have another layout."""
        if "loss" in state["critics"]:
            raise ValueError("this checkpoint holds TorchRL SACLoss critics (written by latent-mpc < 0.3); resume "
                             "it with that version, or start the run afresh")
        self.actor.load_state_dict(state["policy"]["actor"])
        if self.policy is not self.actor:
            self.policy.load_state_dict(state["policy"]["ema"])
        self.norm.load_state_dict(state["policy"]["norm"])
        self.critics.load_state_dict(state["critics"]["critics"])
        self.target.load_state_dict(state["critics"]["target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["critics"]["log_alpha"])
        self.updates = int(state["critics"]["updates"])
        self.opt.load_state_dict(copy.deepcopy(state["optimisers"]["adam"]))
        self.buffer.empty()
        if state["buffer"]["data"] is not None:  # only the filled part is saved, in storage order
            self.buffer.extend(state["buffer"]["data"])
        self.buffer.writer.load_state_dict({"_cursor": state["buffer"]["cursor"]})


def torchrl_reference(agent: SACAgent):
    """TorchRL's ``SACLoss`` over ``agent``'s actor (shared) and copies of its critics and targets, with its
    temperature, floor and discount: the loss :meth:`SACAgent.losses` is tested (same batch, same draws:
    same losses and gradients to float32 rounding) and benchmarked against."""
    from torchrl.modules import ValueOperator
    from torchrl.objectives import SACLoss

    cfg, critics = agent.cfg, agent.critics
    q = ValueOperator(_mlp(critics.obs_dim + len(agent.low), 1, cfg, layer_norm=bool(critics.gains)),
                      in_keys=["observation", "action"])
    loss = SACLoss(agent.actor, q, num_qvalue_nets=cfg.critics, loss_function="l2", alpha_init=cfg.alpha_init,
                   min_alpha=cfg.alpha_min or None, action_spec=agent.action_spec, delay_qvalue=True)
    loss.make_value_estimator(gamma=agent.gamma)
    step = 3 if critics.gains else 2  # TorchRL's MLP: Linear, [LayerNorm], LeakyReLU per hidden layer
    with torch.no_grad():
        loss.log_alpha.copy_(agent.log_alpha)
        for mine, theirs in ((agent.critics, loss.qvalue_network_params), (agent.target, loss.target_qvalue_network_params)):
            flat = theirs.flatten_keys()
            for i, (w, b) in enumerate(zip(mine.weights, mine.biases)):
                flat[f"module.{step * i}.weight"].copy_(w.transpose(1, 2))
                flat[f"module.{step * i}.bias"].copy_(b[:, 0])
            for i, (g, sh) in enumerate(zip(mine.gains, mine.shifts)):
                flat[f"module.{step * i + 1}.weight"].copy_(g[:, 0])
                flat[f"module.{step * i + 1}.bias"].copy_(sh[:, 0])
    return loss
