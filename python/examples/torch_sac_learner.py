#!/usr/bin/env python3
"""SAC in PyTorch as the learner of an anf run (``anf train --learner-bin``).

anf's learner process (in the ``anf`` wheel) does everything but the math: the actors'
transitions, the replay buffer with anf's noise, the replay ratio's updates, params, evaluation
points, logs, checkpoints. This file is the math: the paper's SAC (two 256-unit hidden layers,
Adam at 1e-3 with weight decay 2e-4, discount 0.99, Polyak 0.005, a fixed temperature of 0.2;
every setting is read from the run's config), on any torch device. With ``--algorithm
ANF-SAC`` the input layer of the actor and of both critics is ANF's: sparse at the run's input
sparsity, absent connections exactly 0 with Adam's moments 0 there, and SET's topology update
every ``topology_period`` updates (Static-ANF-SAC: the initial mask kept).

Use::

    anf train --task HalfCheetah-v3 --noise-fraction 0.9 --algorithm SAC \\
        --learner-bin python/examples/torch_sac_learner.py ...

The launcher passes only the run's arguments; choose the device and the thread count with
``ANF_TORCH_DEVICE`` (``cpu``, ``cuda``, ``cuda:1``; default ``cpu``) and ``ANF_TORCH_THREADS``
(default 1), or a wrapper script that adds ``--device`` / ``--threads``. Its interpreter (the
``#!`` line) needs torch and the ``anf`` wheel.
"""

from __future__ import annotations

import argparse
import copy
import io
import itertools
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt
import torch
from torch import nn
from torch.nn import functional as F

from anf import learner

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them, the last one linear."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def input_layer(net: nn.Module) -> nn.Linear:
    """The first layer of an :func:`mlp`."""
    assert isinstance(net, nn.Sequential) and isinstance(net[0], nn.Linear)
    return net[0]


class SparseInput:
    """ANF's sparse input layer on a ``torch.nn.Linear``: a fixed count of connections (a mask),
    the absent ones held at exactly 0 with zero gradients (so Adam's moments stay 0 there: the
    paper's MaskAdam), and SET's topology update (drop the smallest magnitudes, grow as many at
    random absent positions, new weights 0, their moments reset)."""

    def __init__(self, layer: nn.Linear, sparsity: float, generator: torch.Generator) -> None:
        self.layer = layer
        total = layer.weight.numel()
        self.count = round((1.0 - sparsity) * total)
        chosen = torch.randperm(total, generator=generator, device="cpu")[: self.count]
        mask = torch.zeros(total, dtype=torch.bool)
        mask[chosen] = True
        self.mask = mask.view_as(layer.weight).to(layer.weight.device)
        with torch.no_grad():
            layer.weight.mul_(self.mask)
        layer.weight.register_hook(lambda grad: grad * self.mask)  # type: ignore[no-untyped-call]

    def update_topology(
        self, drop_fraction: float, optimizer: torch.optim.Optimizer, generator: torch.Generator
    ) -> None:
        weight = self.layer.weight
        k = round(drop_fraction * self.count)
        if k == 0:
            return
        with torch.no_grad():
            flat_mask = self.mask.view(-1)
            magnitude = weight.abs().view(-1).masked_fill(~flat_mask, math.inf)
            flat_mask[torch.topk(magnitude, k, largest=False).indices] = False
            absent = (~flat_mask).nonzero().squeeze(1).cpu()
            grown = absent[torch.randperm(len(absent), generator=generator)[:k]].to(weight.device)
            flat_mask[grown] = True
            weight.mul_(self.mask)
            for moment in optimizer.state.get(weight, {}).values():
                if isinstance(moment, torch.Tensor) and moment.shape == weight.shape:
                    moment.mul_(self.mask)

    def coo(self) -> learner.SparseLayer:
        """The layer as anf's actors take a sparse layer."""
        indices = self.mask.nonzero().T
        weight = self.layer.weight.detach()
        return {
            "indices": indices.cpu().numpy(),
            "values": weight[self.mask].cpu().numpy(),
            "shape": (weight.shape[0], weight.shape[1]),
            "bias": self.layer.bias.detach().cpu().numpy(),
        }


class TorchSac:
    """SAC with twin critics and target critics (an :class:`anf.learner.Trainer`); with the run's
    algorithm ANF-SAC (or Static-ANF-SAC), every network's input layer is sparse."""

    def __init__(self, setup: learner.Setup, device: str, threads: int) -> None:
        torch.set_num_threads(threads)
        torch.manual_seed(setup["seed"])
        agent = setup["config"]["agent"]
        if agent["variant"]["algorithm"] != "Sac":
            raise ValueError(f"this example is SAC; the run's algorithm is {agent['variant']['algorithm']}")
        temperature = agent["temperature"]
        if temperature["kind"] != "fixed":
            raise ValueError(f"this example keeps SAC's temperature fixed; the run's is {temperature}")
        self.device = torch.device(device)
        self.alpha = float(temperature["alpha"])
        self.gamma, self.tau = float(agent["discount"]), float(agent["tau"])
        hidden = list(agent["hidden"])
        obs_dim, action_dim = setup["obs_dim"], setup["action_dim"]
        self.actor = mlp([obs_dim, *hidden, 2 * action_dim]).to(self.device)
        self.critics = nn.ModuleList(mlp([obs_dim + action_dim, *hidden, 1]) for _ in range(2)).to(self.device)
        self.targets = copy.deepcopy(self.critics)
        self.targets.requires_grad_(False)
        lr, decay = float(agent["lr"]), float(agent["weight_decay"])
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr, weight_decay=decay)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=lr, weight_decay=decay)
        low = torch.as_tensor(setup["action_low"], dtype=torch.float32, device=self.device)
        high = torch.as_tensor(setup["action_high"], dtype=torch.float32, device=self.device)
        self.scale, self.offset = (high - low) / 2, (high + low) / 2
        topology = agent["variant"]["topology"]
        if topology["kind"] not in ("dense", "anf", "static_anf"):
            raise ValueError(f"this example is SAC, ANF-SAC or Static-ANF-SAC; the run's topology is {topology}")
        self.sparse: list[SparseInput] = []
        self.topology_period = int(agent["topology_period"]) if topology["kind"] == "anf" else 0
        self.drop_fraction = float(agent["drop_fraction"])
        self.generator = torch.Generator().manual_seed(setup["seed"])
        if topology["kind"] != "dense":
            first = [input_layer(self.actor), *(input_layer(critic) for critic in self.critics)]
            self.sparse = [SparseInput(layer, float(topology["input_sparsity"]), self.generator) for layer in first]
            # A target keeps its online network's connections.
            with torch.no_grad():
                for target, online in zip(self.targets, self.sparse[1:], strict=True):
                    input_layer(target).weight.copy_(online.layer.weight)
        self.updates = 0

    def _act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A sampled action in the action box and its log-probability."""
        mean, log_std = self.actor(obs).chunk(2, dim=-1)
        std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        u = mean + std * torch.randn_like(mean)
        # log N(u; mean, std) minus the tanh correction, in the stable softplus form.
        log_prob = (-0.5 * ((u - mean) / std) ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return self.offset + self.scale * torch.tanh(u), log_prob

    def _q(self, nets: nn.ModuleList, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, action], dim=-1)
        return nets[0](x).squeeze(-1), nets[1](x).squeeze(-1)

    def update(self, batch: learner.Batch) -> Mapping[str, float]:
        # One noisy version of the observations per forward pass, as anf's learner reads them
        # (with noise stored in the replay there is one, shared).
        def obs(views: tuple[npt.NDArray[np.float32], ...], i: int) -> torch.Tensor:
            return torch.from_numpy(views[min(i, len(views) - 1)]).to(self.device)

        action = torch.from_numpy(batch.action).to(self.device)
        reward = torch.from_numpy(batch.reward).to(self.device)
        terminated = torch.from_numpy(batch.terminated).to(self.device)
        with torch.no_grad():
            next_action, next_log_prob = self._act(obs(batch.next_obs, 0))
            q1_next, q2_next = self._q(self.targets, obs(batch.next_obs, 1), next_action)
            target = reward + self.gamma * (1 - terminated) * (torch.min(q1_next, q2_next) - self.alpha * next_log_prob)
        q1, q2 = self._q(self.critics, obs(batch.obs, 0), action)
        qf1_loss, qf2_loss = F.mse_loss(q1, target), F.mse_loss(q2, target)
        self.critic_opt.zero_grad(set_to_none=True)
        (qf1_loss + qf2_loss).backward()  # type: ignore[no-untyped-call]
        self.critic_opt.step()

        new_action, log_prob = self._act(obs(batch.obs, 1))
        q1_pi, q2_pi = self._q(self.critics, obs(batch.obs, 2), new_action)
        actor_loss = (self.alpha * log_prob - torch.min(q1_pi, q2_pi)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()  # type: ignore[no-untyped-call]
        self.actor_opt.step()
        with torch.no_grad():
            for p, t in zip(self.critics.parameters(), self.targets.parameters(), strict=True):
                t.lerp_(p, self.tau)
            for target_net, online in zip(self.targets, self.sparse[1:], strict=False):
                input_layer(target_net).weight.mul_(online.mask)
        self.updates += 1
        if self.topology_period and self.updates % self.topology_period == 0:
            self.sparse[0].update_topology(self.drop_fraction, self.actor_opt, self.generator)
            for layer in self.sparse[1:]:
                layer.update_topology(self.drop_fraction, self.critic_opt, self.generator)
        return {
            "qf1_loss": qf1_loss.item(),
            "qf2_loss": qf2_loss.item(),
            "qf1_mean": q1.mean().item(),
            "qf2_mean": q2.mean().item(),
            "actor_loss": actor_loss.item(),
            "alpha": self.alpha,
            "log_prob": log_prob.mean().item(),
        }

    def policy(self) -> learner.PolicyParams:
        layers: list[learner.DenseLayer | learner.SparseLayer] = [
            {"weight": m.weight.detach().cpu().numpy(), "bias": m.bias.detach().cpu().numpy()}
            for m in self.actor
            if isinstance(m, nn.Linear)
        ]
        if self.sparse:
            layers[0] = self.sparse[0].coo()
        return {"head": "tanh_gaussian", "layers": layers}

    def state(self) -> bytes:
        buffer = io.BytesIO()
        torch.save(
            {
                "actor": self.actor.state_dict(),
                "critics": self.critics.state_dict(),
                "targets": self.targets.state_dict(),
                "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(),
                "rng": torch.get_rng_state(),
                "masks": [layer.mask for layer in self.sparse],
                "generator": self.generator.get_state(),
                "updates": self.updates,
            },
            buffer,
        )
        return buffer.getvalue()

    def load_state(self, data: bytes) -> None:
        saved = torch.load(io.BytesIO(data), map_location=self.device, weights_only=True)
        self.actor.load_state_dict(saved["actor"])
        self.critics.load_state_dict(saved["critics"])
        self.targets.load_state_dict(saved["targets"])
        self.actor_opt.load_state_dict(saved["actor_opt"])
        self.critic_opt.load_state_dict(saved["critic_opt"])
        torch.set_rng_state(saved["rng"])
        for layer, mask in zip(self.sparse, saved["masks"], strict=True):
            layer.mask.copy_(mask)
        self.generator.set_state(saved["generator"])
        self.updates = int(saved["updates"])


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default=os.environ.get("ANF_TORCH_DEVICE", "cpu"), help="a torch device")
    parser.add_argument("--threads", type=int, default=int(os.environ.get("ANF_TORCH_THREADS", "1")))
    ours, _ = parser.parse_known_args(argv)
    if ours.threads < 1:
        parser.error(f"--threads must be at least 1, got {ours.threads}")
    learner.run(lambda setup: TorchSac(setup, ours.device, ours.threads), argv)


if __name__ == "__main__":
    main()
