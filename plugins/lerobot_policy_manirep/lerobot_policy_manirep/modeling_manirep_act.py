"""`ManirepActPolicy`: manirep's ACT network (LeRobot's `ACT` over token maps) in LeRobot's
policy interface, so `lerobot-train` trains it and `lerobot-rollout` runs it.

The network, its loss and its token layout are `pipeline.policies.act.ActPolicy`, the same the
manirep train stage builds; the processors have already normalised every input.
Shape legend: B batch, V views (token columns), N tokens, D dim, P state, E text, C chunk, A action.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import torch
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from lerobot_policy_manirep.configuration_manirep_act import ManirepActConfig
from pipeline.policies.act import ActPolicy
from pipeline.policies.config import ActArch, ActConfig
from pipeline.policies.text import embed_instructions


def network_config(config: ManirepActConfig, text_dim: int) -> ActConfig:
    """manirep's `ActConfig` for the dataset's shapes and the plugin's ACT settings."""
    features = config.token_features
    tokens, dim = next(iter(features.values())).shape
    arch = {f.name: getattr(config, f.name) for f in dataclasses.fields(ActArch)}
    shapes = {"proprio_dim": config.robot_state_feature.shape[0], "text_dim": text_dim,
              "action_dim": config.action_feature.shape[0]}  # fmt: skip
    return ActConfig(kind=config.kind_of(tokens), views=len(features), tokens=tokens,
                     token_dim=dim, **shapes, **arch)  # fmt: skip


class ManirepActPolicy(PreTrainedPolicy):
    """ACT over frozen feature tokens plus a task-embedding token (`--policy.type=manirep_act`)."""

    config_class = ManirepActConfig
    name = "manirep_act"

    def __init__(self, config: ManirepActConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        self._embeddings: dict[str, Tensor] = {}
        text_dim = self._embed(["a task"]).shape[1]
        self.model = ActPolicy(network_config(config, text_dim))
        self.reset()

    def _embed(self, tasks: list[str]) -> Tensor:
        """(B,) task strings -> (B, E) sentence embeddings, each string computed once."""
        new = sorted({t for t in tasks if t not in self._embeddings})
        if new:
            vectors = embed_instructions(new, self.config.text_model)
            self._embeddings.update(
                {t: torch.from_numpy(v) for t, v in zip(new, vectors, strict=True)}
            )
        return torch.stack([self._embeddings[t] for t in tasks])

    def _inputs(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor, Tensor]:
        """(B, 1, V, N, D) tokens, (B, 1, P) state, (B, E) task embedding from a LeRobot batch."""
        tokens = torch.stack([batch[k] for k in self.config.token_features], dim=1)[:, None]
        state = batch["observation.state"][:, None]
        tasks = batch.get("task") or ["a task"] * len(state)
        tasks = [tasks] if isinstance(tasks, str) else list(tasks)
        return tokens.float(), state.float(), self._embed(tasks).to(state.device)

    def get_optim_params(self) -> Any:
        return self.parameters()

    def reset(self) -> None:
        self._queue: deque[Tensor] = deque([], maxlen=self.config.n_action_steps)
        coeff = self.config.temporal_ensemble_coeff
        self._ensembler = (
            None if coeff is None else ACTTemporalEnsembler(coeff, self.config.chunk_size)
        )

    def forward(self, batch: dict[str, Any]) -> tuple[Tensor, dict]:
        """ACT's loss (L1 over the unpadded chunk plus kl_weight * KL) on a training batch."""
        tokens, state, task = self._inputs(batch)
        valid = ~batch["action_is_pad"][:, None]  # (B, 1, C)
        target = batch["action"][:, None].float()  # (B, 1, C, A)
        loss = self.model.loss({"tokens": tokens, "proprio": state, "task": task,
                                "target": target, "valid": valid})  # fmt: skip
        return loss, {"loss": loss.item()}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        """(B, C, A) normalised actions of the current step."""
        self.eval()
        return self.model(*self._inputs(batch))[:, -1]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        """The next action: a new chunk's first `n_action_steps` are queued and run in order (with
        `temporal_ensemble_coeff`: every step's chunk, ensembled as LeRobot's ACT does)."""
        if self._ensembler is not None:
            return self._ensembler.update(self.predict_action_chunk(batch))
        if not self._queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._queue.extend(chunk.transpose(0, 1))
        return self._queue.popleft()
