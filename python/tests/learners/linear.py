"""A linear tanh-Gaussian policy with a deterministic update, for the learner end's tests.

The mean is ``W @ obs`` (one dense layer), the log_std a constant. Each update moves ``W``
toward the batch's actions weighted by their rewards: nothing that learns well, but every
number is a function of the batches anf hands it, so two runs with one seed agree bit for bit.
Environment variables make it misbehave on purpose: ``ANF_TEST_LEARNER_FAULT`` = ``shape``
(a policy of the wrong width), ``nan`` (a non-finite weight after 100 updates), ``exit`` (exits
at once), ``raise`` (update raises after 100 updates). With ``ANF_TEST_LEARNER_DUMP`` set to a
folder, every policy it hands out is saved there as ``weight-<updates>.npy``. It logs the
index of each update as the user scalar ``update_index``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from anf import learner

LOG_STD = -1.0
LR = 1e-3


class Linear:
    """A :class:`anf.learner.Trainer`."""

    def __init__(self, setup: learner.Setup) -> None:
        self.obs_dim = setup["obs_dim"]
        self.action_dim = setup["action_dim"]
        self.weight: npt.NDArray[np.float32] = np.zeros((self.action_dim, self.obs_dim), dtype=np.float32)
        self.updates = 0
        self.fault = os.environ.get("ANF_TEST_LEARNER_FAULT", "")
        self.dump = os.environ.get("ANF_TEST_LEARNER_DUMP")
        if self.fault == "exit":
            sys.exit(3)

    def update(self, batch: learner.Batch) -> Mapping[str, float]:
        obs = batch.obs[0]
        target = batch.action * batch.reward[:, None]
        self.weight += np.float32(LR) * (target.T @ obs) / np.float32(len(batch.reward))
        self.updates += 1
        if self.fault == "raise" and self.updates == 100:
            raise RuntimeError("the test learner's update failed on purpose")
        # A column of its own in metrics.csv: each row's value is the mean over its block.
        learner.log(update_index=self.updates)
        return {"qf1_loss": float(np.mean(batch.reward)), "actor_loss": float(np.mean(np.abs(self.weight)))}

    def policy(self) -> learner.PolicyParams:
        if self.dump:
            np.save(os.path.join(self.dump, f"weight-{self.updates}.npy"), self.weight)
        weight = np.concatenate([self.weight, np.zeros_like(self.weight)])
        bias = np.concatenate([np.zeros(self.action_dim), np.full(self.action_dim, LOG_STD)]).astype(np.float32)
        if self.fault == "shape":
            weight = weight[:, 1:]
        if self.fault == "nan" and self.updates >= 100:
            weight = weight.copy()
            weight[0, 0] = np.nan
        return {"head": "tanh_gaussian", "layers": [{"weight": weight, "bias": bias}]}

    def state(self) -> bytes:
        return np.int64(self.updates).tobytes() + self.weight.tobytes()

    def load_state(self, data: bytes) -> None:
        self.updates = int(np.frombuffer(data[:8], dtype=np.int64)[0])
        weight = np.frombuffer(data[8:], dtype=np.float32)
        self.weight = weight.reshape(self.action_dim, self.obs_dim).copy()


if __name__ == "__main__":
    learner.run(Linear)
