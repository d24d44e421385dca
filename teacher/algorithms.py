"""CoMOPPO and its baselines (PPO on a weighted sum, P3O) on multi-reward, multi-cost rollouts.

All three share the rollout storage, the per-(stage, reward term) reward normalization, the
multi-head critics and GAE per head; they differ only in how the actor's loss is formed
(SPEC §3):
- comoppo: A = A_R/Std[A_R] - eta * sum_j A_Cj/Std[A_Cj] * 1[J_Cj > d_j/(1-gamma)]
J_C is estimated either as released (batch mean of the cost lambda-return, `jc_estimate
"lambda_return"`) or, by default, as the mean per-step cost over the steps of the stages where the
cost is defined (`"defined"`): a cost that outputs its threshold in every other stage otherwise
sits on its own limit and flags on critic noise (docs/results.md, the sit plateau).
- ppo: one advantage of the weighted sum sum_i w_i r_i - sum_j b_j c_j (weights recorded)
- p3o: clipped reward surrogate + kappa * sum_j ReLU(clipped cost surrogate + (1-g)J_Cj - d_j)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from teacher.modules import MLPActor, MultiHeadCritic

ALGOS = ("comoppo", "ppo", "p3o")
JC_ESTIMATES = ("defined", "lambda_return")
FAIL_REWARDS = ("raw_zero", "mean")
STAGE_TRACES = ("chain", "cut")


@dataclass
class AlgoConfig:
    """Hyper-parameters. Released CoMOPPO values in comments where this default differs."""

    algo: str = "comoppo"
    gamma: float = 0.99
    lam: float = 0.97
    clip: float = 0.2  # released 0.03
    target_kl: float = 0.01  # released 0.002 (adaptive lr x/÷1.5 around it)
    actor_lr: float = 3e-4  # released 3e-5
    critic_lr: float = 1e-3  # released 3e-4
    lr_min: float = 1e-5
    lr_max: float = 3e-3
    epochs: int = 2  # released: 20 actor + 20 critic full-batch iterations (4 before session 3)
    minibatches: int = 4
    eta: float = 10.0  # constraint ratio, as released
    kappa: float = 10.0  # P3O penalty
    init_std: float = 1.0
    hidden: tuple[int, ...] = (256, 128, 64)
    max_grad_norm: float = 1.0
    stage_credit: bool = True  # a stage change credits r/(1-gamma); a fail charges c/(1-gamma)
    # the reward trace at a stage change: "chain" (released code: every normalized reward is
    # shifted by +1 std, so a fail, which bootstraps 0, is one std below every stage's mean
    # per step; a stage change credits r/(1-gamma) and the trace goes on into the next stage,
    # so an earlier stage sees what it leads to) or "cut" (sessions 1-3: the trace stops at a
    # stage change, each stage sees only its own rewards; a fail bootstraps `fail_reward`)
    stage_trace: str = "chain"
    # reward value of a fail: "raw_zero" (the dead state earns raw reward 0 from then on, in the
    # failed stage's normalized units, capped at the stage mean) or "mean" (0 normalized: a
    # fail is worth an average step, as before; touching down early in the air was then free)
    fail_reward: str = "raw_zero"
    # weight of the left/right mirror loss on the actor's mean (0: off; needs set_mirror)
    symmetry: float = 0.0
    # 0: the loss is symmetry * mean squared mirror error. > 0: the released code's hinge,
    # symmetry * mean |mirror error| added only while that mean exceeds this threshold
    # (released: coefficient 10, threshold 0.2 in normalized action units)
    symmetry_threshold: float = 0.0
    ppo_cost_weight: float = 0.1  # ppo: b_j = ppo_cost_weight / d_j
    # J_C estimate: "defined" (per-step mean over the stages defining the cost; a fail step
    # weighs 1/(1-gamma) steps) or "lambda_return" (released: batch mean of the lambda-return)
    jc_estimate: str = "defined"
    # normalized rewards are clipped to +-reward_clip (0: off): a violent but promising move
    # (a lift-off) is not drowned by the energy term of a stage whose std comes from standing
    reward_clip: float = 5.0
    # reward term name -> preference, replacing the task's (recorded in config.json)
    preference_overrides: dict[str, float] = field(default_factory=dict)

    @classmethod
    def released(cls, algo: str = "comoppo") -> AlgoConfig:
        """The released code's values (SPEC §3), for 1000 envs x 10 steps on a GPU."""
        return cls(
            algo=algo,
            clip=0.03,
            target_kl=0.002,
            actor_lr=3e-5,
            critic_lr=3e-4,
            epochs=20,
            minibatches=1,
            eta=10.0,
            jc_estimate="lambda_return",
            reward_clip=0.0,
        )

    def to_dict(self) -> dict:
        return asdict(self)


class StageRewardNormalizer:
    """Running mean/std of each raw reward term, kept per stage (nstage, nrew)."""

    def __init__(self, nstage: int, nrew: int):
        self.mean = np.zeros((nstage, nrew))
        self.var = np.ones((nstage, nrew))
        self.count = np.full((nstage, 1), 1e-4)

    def update(self, stage: np.ndarray, r: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Add a batch; rows with valid False (a diverged simulation's step) are left out."""
        if valid is not None:
            stage, r = stage[valid], r[valid]
        for s in np.unique(stage):  # a loop over stages, not envs
            x = r[stage == s]
            b = len(x)
            bm, bv = x.mean(0), x.var(0)
            tot = self.count[s] + b
            d = bm - self.mean[s]
            self.mean[s] += d * b / tot
            self.var[s] = (
                self.var[s] * self.count[s] + bv * b + d**2 * self.count[s] * b / tot
            ) / tot
            self.count[s] = tot

    def __call__(self, stage: np.ndarray, r: np.ndarray, clip: float = 0.0) -> np.ndarray:
        z = (r - self.mean[stage]) / np.sqrt(self.var[stage] + 1e-8)
        return np.clip(z, -clip, clip) if clip > 0 else z

    def reset(self) -> None:
        """Forget the statistics (e.g. ones polluted by diverged simulations)."""
        self.__init__(*self.mean.shape)

    def state_dict(self) -> dict:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, d: dict) -> None:
        self.mean, self.var, self.count = (np.asarray(d[k]) for k in ("mean", "var", "count"))


class Rollout:
    """T x N storage of one batch of experience."""

    def __init__(self, T: int, N: int, obs_dim: int, act_dim: int, nrew: int, ncost: int):
        z = torch.zeros
        self.obs = z(T, N, obs_dim)
        self.actions = z(T, N, act_dim)
        self.logp = z(T, N)
        self.rewards = z(T, N, nrew)  # normalized
        self.costs = z(T, N, ncost)  # raw
        self.v_r = z(T + 1, N, nrew)
        self.v_c = z(T + 1, N, ncost)
        self.cut_r = z(T, N)  # reward bootstrap cut (stage change, fail)
        self.cut_c = z(T, N)  # cost bootstrap cut (fail)
        self.boot_r = z(T, N, nrew)  # value added at a cut or timeout
        self.boot_c = z(T, N, ncost)
        self.stage = torch.zeros(T, N, dtype=torch.long)  # stage the step's costs came from
        self.failed = torch.zeros(T, N, dtype=torch.bool)
        self.T, self.N = T, N


def gae(
    rew: torch.Tensor,
    values: torch.Tensor,
    cut: torch.Tensor,
    boot: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE per head. At a cut the next value is `boot` instead of V(s'); traces stop there."""
    T = rew.shape[0]
    adv = torch.zeros_like(values[0])
    advs = torch.zeros_like(rew)
    for t in reversed(range(T)):
        c = cut[t].unsqueeze(-1)
        next_v = (1 - c) * values[t + 1] + boot[t]
        delta = rew[t] + gamma * next_v - values[t]
        adv = delta + gamma * lam * (1 - c) * adv
        advs[t] = adv
    return advs, advs + values[:-1]


def _std(x: torch.Tensor) -> torch.Tensor:
    return (x - x.mean()) / (x.std() + 1e-8)


class MultiObjectivePPO:
    """The shared learner; `algo` picks how advantages enter the actor loss."""

    def __init__(
        self,
        cfg: AlgoConfig,
        obs_dim: int,
        act_dim: int,
        nstage: int,
        preferences: np.ndarray,
        thresholds: np.ndarray,
        cost_defined: np.ndarray | None = None,
    ):
        """`cost_defined` (nstage, ncost) bool: where each cost has a formula (default: all)."""
        if cfg.algo not in ALGOS:
            raise ValueError(f"unknown algorithm {cfg.algo!r}; choose from {ALGOS}")
        if cfg.jc_estimate not in JC_ESTIMATES:
            raise ValueError(f"unknown jc_estimate {cfg.jc_estimate!r}; choose {JC_ESTIMATES}")
        if cfg.stage_trace not in STAGE_TRACES:
            raise ValueError(f"unknown stage_trace {cfg.stage_trace!r}; choose {STAGE_TRACES}")
        if cfg.fail_reward not in FAIL_REWARDS:
            raise ValueError(f"unknown fail_reward {cfg.fail_reward!r}; choose {FAIL_REWARDS}")
        self.cfg = cfg
        self.nrew, self.ncost = len(preferences), len(thresholds)
        self.pref = torch.as_tensor(preferences, dtype=torch.float32)
        self.d = torch.as_tensor(thresholds, dtype=torch.float32)
        if cost_defined is None:
            cost_defined = np.ones((nstage, self.ncost), dtype=bool)
        if cost_defined.shape != (nstage, self.ncost):
            raise ValueError(f"cost_defined shape {cost_defined.shape} != {(nstage, self.ncost)}")
        self.cost_defined = torch.as_tensor(cost_defined, dtype=torch.bool)
        self.actor = MLPActor(obs_dim, act_dim, cfg.hidden, cfg.init_std)
        # one critic network, one value head per reward term and per cost term
        self.critic = MultiHeadCritic(obs_dim, self.nrew + self.ncost, cfg.hidden)
        self.opt_actor = torch.optim.Adam(
            [p for p in self.actor.parameters() if p.requires_grad], lr=cfg.actor_lr
        )
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.rew_norm = StageRewardNormalizer(nstage, self.nrew)
        self.actor_lr = cfg.actor_lr
        # ppo baseline weights: recorded in the config and logs
        self.ppo_cost_w = cfg.ppo_cost_weight / self.d
        self.mirror = None  # teacher.symmetry.Mirror, for cfg.symmetry > 0

    def set_mirror(self, mirror) -> None:
        """Enable the symmetry loss with this observation/action mirror."""
        self.mirror = mirror

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(
        self, obs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        dist = self.actor.distribution(obs)
        a = dist.sample()
        v_r, v_c = self.values(obs)
        return a, dist.log_prob(a).sum(-1), v_r, v_c

    @torch.no_grad()
    def values(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v = self.critic(obs)
        return v[:, : self.nrew], v[:, self.nrew :]

    def update_normalizers(self, obs: torch.Tensor) -> None:
        self.actor.normalizer.update(obs)
        self.critic.normalizer.update(obs)

    # ------------------------------------------------------------------ update
    def update(self, ro: Rollout) -> dict[str, float]:
        cfg = self.cfg
        adv_r, ret_r = gae(ro.rewards, ro.v_r, ro.cut_r, ro.boot_r, cfg.gamma, cfg.lam)
        adv_c, ret_c = gae(ro.costs, ro.v_c, ro.cut_c, ro.boot_c, cfg.gamma, cfg.lam)
        # J_C in lambda-return units, against d / (1 - gamma)
        j_c = self.estimate_jc(ro, ret_c)
        limit = self.d / (1 - cfg.gamma)
        violated = (j_c > limit).float()
        flat = lambda x: x.reshape(ro.T * ro.N, *x.shape[2:])  # noqa: E731
        obs, act, logp_old = flat(ro.obs), flat(ro.actions), flat(ro.logp)
        adv_r, adv_c, ret_r, ret_c = flat(adv_r), flat(adv_c), flat(ret_r), flat(ret_c)
        if cfg.algo == "comoppo":
            a_r = (self.pref * (adv_r - adv_r.mean(0))).sum(-1)
            adv = _std(a_r)
            for j in range(self.ncost):
                if violated[j] > 0:
                    adv = adv - cfg.eta * _std(adv_c[:, j])
            adv = _std(adv)
        elif cfg.algo == "ppo":
            adv = _std((self.pref * adv_r).sum(-1) - (self.ppo_cost_w * adv_c).sum(-1))
        else:  # p3o
            adv = _std((self.pref * adv_r).sum(-1))
            adv_cn = adv_c - adv_c.mean(0)
        n = obs.shape[0]
        mb = n // cfg.minibatches
        kl_mean = 0.0
        stats = {"actor_loss": 0.0, "critic_loss": 0.0, "kl": 0.0, "epochs_run": 0}
        stop = False
        for _epoch in range(cfg.epochs):
            perm = torch.randperm(n)
            for k in range(cfg.minibatches):
                idx = perm[k * mb : (k + 1) * mb]
                dist = self.actor.distribution(obs[idx])
                logp = dist.log_prob(act[idx]).sum(-1)
                ratio = torch.exp(logp - logp_old[idx])
                clipped = torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip)
                a = adv[idx]
                loss = -torch.min(ratio * a, clipped * a).mean()
                if cfg.symmetry > 0 and self.mirror is not None:
                    # the mirrored state's action is the mirrored action
                    mu_m = self.actor(self.mirror.obs(obs[idx]))
                    if cfg.symmetry_threshold > 0:  # released: a hinge on the mean |error|
                        sym = (mu_m - self.mirror.act(dist.mean).detach()).abs().mean()
                        if sym > cfg.symmetry_threshold:
                            loss = loss + cfg.symmetry * sym
                    else:
                        sym = ((mu_m - self.mirror.act(dist.mean)) ** 2).mean()
                        loss = loss + cfg.symmetry * sym
                    stats["symmetry_loss"] = stats.get("symmetry_loss", 0.0) + float(sym.detach())
                if cfg.algo == "p3o":
                    for j in range(self.ncost):
                        ac = adv_cn[idx, j]
                        surr_c = torch.max(ratio * ac, clipped * ac).mean()
                        gap = (1 - cfg.gamma) * (surr_c + j_c[j]) - self.d[j]
                        loss = loss + cfg.kappa * torch.relu(gap)
                self.opt_actor.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                self.opt_actor.step()
                # critics: MSE to the lambda-returns of every head
                v = self.critic(obs[idx])
                v_loss = ((v[:, : self.nrew] - ret_r[idx]) ** 2).mean() + (
                    (v[:, self.nrew :] - ret_c[idx]) ** 2
                ).mean()
                self.opt_critic.zero_grad()
                v_loss.backward()
                torch.nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                self.opt_critic.step()
                stats["actor_loss"] += float(loss.detach())
                stats["critic_loss"] += float(v_loss.detach())
            # KL-based step control: adaptive lr, early stop past 2x the target
            with torch.no_grad():
                kl_mean = float(
                    (logp_old - self.actor.distribution(obs).log_prob(act).sum(-1)).mean()
                )
            stats["epochs_run"] += 1
            if kl_mean > 2 * cfg.target_kl:
                stop = True
            if stop:
                break
        if kl_mean > cfg.target_kl * 2:
            self.actor_lr = max(cfg.lr_min, self.actor_lr / 1.5)
        elif kl_mean < cfg.target_kl / 2:
            self.actor_lr = min(cfg.lr_max, self.actor_lr * 1.5)
        for g in self.opt_actor.param_groups:
            g["lr"] = self.actor_lr
        nb = max(1, stats["epochs_run"] * cfg.minibatches)
        stats["actor_loss"] /= nb
        stats["critic_loss"] /= nb
        if "symmetry_loss" in stats:
            stats["symmetry_loss"] /= nb
        stats["kl"] = kl_mean
        stats["actor_lr"] = self.actor_lr
        for j in range(self.ncost):
            stats[f"J_C{j}"] = float(j_c[j] * (1 - cfg.gamma))  # per-step units, vs d
            stats[f"violated{j}"] = float(violated[j])
        return stats

    def estimate_jc(self, ro: Rollout, ret_c: torch.Tensor) -> torch.Tensor:
        """(ncost,) J_C in lambda-return units (a per-step value times 1/(1-gamma))."""
        if self.cfg.jc_estimate == "lambda_return":
            return ret_c.reshape(-1, self.ncost).mean(0)
        # per-step mean over the steps of the stages that define each cost; a fail step
        # counts as 1/(1-gamma) steps of its cost, as the fail charge in the returns does
        mask = self.cost_defined[ro.stage].float()  # (T, N, ncost)
        w = torch.where(ro.failed, 1.0 / (1 - self.cfg.gamma), 1.0).unsqueeze(-1) * mask
        # no step of a defining stage in the batch: 0 / eps = 0, not violated
        mean = (w * ro.costs).sum((0, 1)) / w.sum((0, 1)).clamp(min=1e-8)
        return mean / (1 - self.cfg.gamma)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "opt_actor": self.opt_actor.state_dict(),
            "opt_critic": self.opt_critic.state_dict(),
            "rew_norm": self.rew_norm.state_dict(),
            "actor_lr": self.actor_lr,
        }

    def load_state_dict(self, d: dict) -> None:
        self.actor.load_state_dict(d["actor"])
        self.critic.load_state_dict(d["critic"])
        self.opt_actor.load_state_dict(d["opt_actor"])
        self.opt_critic.load_state_dict(d["opt_critic"])
        self.rew_norm.load_state_dict(d["rew_norm"])
        self.actor_lr = d["actor_lr"]
