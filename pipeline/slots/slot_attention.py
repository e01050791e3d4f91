"""Slot Attention (Locatello et al. 2020) and its slot initialisers.

Softmax over slots (slots compete for each input), attention renormalised over inputs into a
weighted mean, a GRU update and a residual MLP, repeated `iters` times. Initialisers: `RandomInit`
(learned mean and log-std, a fresh Gaussian draw per call, as in the paper), `LearnedInit` (one
learned query per slot, as in BO-QSA, Jia et al. 2023) and `kmeans_init` (the means of a k-means
partition of the frame; in neither DINOSAUR nor VIDEOSAUR). With `straight_through`, the slots are
detached before the last iteration and `init - init.detach()` is added (BO-QSA's trick): the last
iteration's gradient reaches the initial queries directly, which breaks slot symmetry early.
Parameter names follow VIDEOSAUR's, so released checkpoints map onto these modules key by key.
Shape legend: B batch, N inputs, D input dim, K slots, S slot dim.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.errors import InputError


class MLP(nn.Module):
    """`layers`: [LayerNorm] Linear ReLU ... Linear; optionally residual (input added back)."""

    def __init__(
        self,
        inp: int,
        out: int,
        hidden: tuple[int, ...],
        layer_norm: bool = False,
        residual: bool = False,
    ) -> None:
        super().__init__()
        if residual and inp != out:
            raise InputError(f"a residual MLP needs inp == out, got {inp} and {out}")
        layers: list[nn.Module] = [nn.LayerNorm(inp)] if layer_norm else []
        dims = (inp, *hidden)
        for a, b in zip(dims[:-1], dims[1:], strict=False):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(dims[-1], out))
        self.layers = nn.Sequential(*layers)
        self.residual = residual

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.layers(x)
        return x + y if self.residual else y


class RandomInit(nn.Module):
    """K slots drawn from one learned diagonal Gaussian: (B,) -> (B, K, S)."""

    def __init__(self, n_slots: int, dim: int) -> None:
        super().__init__()
        self.n_slots, self.dim = n_slots, dim
        self.mean = nn.Parameter(torch.zeros(1, 1, dim))
        self.log_std = nn.Parameter(torch.full((1, 1, dim), dim**-0.5).log())

    def forward(self, batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
        noise = torch.randn(batch_size, self.n_slots, self.dim, generator=generator)
        return self.mean + noise.to(self.mean) * self.log_std.exp()


class LearnedInit(nn.Module):
    """One learned query per slot (BO-QSA): (B,) -> (B, K, S), the same for every sample.

    While training with `noise` > 0, each sample's queries get Gaussian noise of std
    `noise * S ** -0.5` (their initial scale); `set_query_noise` sets it step by step."""

    def __init__(self, n_slots: int, dim: int) -> None:
        super().__init__()
        self.n_slots, self.dim = n_slots, dim
        self.slots = nn.Parameter(torch.randn(1, n_slots, dim) * dim**-0.5)
        self.noise = 0.0

    def forward(self, batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
        slots = self.slots.expand(batch_size, -1, -1)
        if not (self.training and self.noise > 0):
            return slots
        draw = torch.randn(slots.shape, generator=generator).to(slots)
        return slots + self.noise * self.dim**-0.5 * draw


def query_noise_at(step: int, noise: float, steps: int) -> float:
    """The noise scale at 0-based `step`: `noise` falling linearly to 0 at `steps`."""
    return noise * max(0.0, 1.0 - step / steps)


def set_query_noise(model: nn.Module, scale: float) -> None:
    """Set the training noise of every `LearnedInit` in `model`."""
    for module in model.modules():
        if isinstance(module, LearnedInit):
            module.noise = scale


def kmeans(x: torch.Tensor, k: int, iters: int = 10) -> torch.Tensor:
    """(B, N, D) -> (B, N) cluster ids: farthest-point init from the point nearest the mean, Lloyd
    iterations, clusters ordered by size (largest first). Deterministic; per-sample independent."""
    b, n, _ = x.shape
    first = (x - x.mean(1, keepdim=True)).pow(2).sum(-1).argmin(1)
    picks = [first]
    dist = torch.cdist(x, x[torch.arange(b), first][:, None]).squeeze(-1)
    for _ in range(1, k):
        picks.append(dist.argmax(1))
        dist = torch.minimum(
            dist, torch.cdist(x, x[torch.arange(b), picks[-1]][:, None]).squeeze(-1)
        )
    centers = torch.stack([x[torch.arange(b), p] for p in picks], 1)
    for _ in range(iters):
        assign = torch.cdist(x, centers).argmin(-1)
        onehot = F.one_hot(assign, k).float()
        count = onehot.sum(1)[..., None]
        centers = torch.where(
            count > 0, torch.einsum("bnk,bnd->bkd", onehot, x) / count.clamp_min(1), centers
        )
    assign = torch.cdist(x, centers).argmin(-1)
    sizes = F.one_hot(assign, k).sum(1)
    rank = torch.argsort(torch.argsort(-sizes, dim=1, stable=True), dim=1)
    return torch.gather(rank, 1, assign)


def kmeans_init(features: torch.Tensor, inputs: torch.Tensor, k: int) -> torch.Tensor:
    """Initial slots from a k-means partition: (B, N, D) features, (B, N, S) projected inputs ->
    (B, K, S), each slot the mean of its cluster's inputs (zero for an empty cluster). The
    partition is cosine k-means over the features, the k-means slots' own grouping, and takes no
    gradient; the means pass gradient to the inputs."""
    assign = kmeans(F.normalize(features.detach(), dim=-1), k)  # (B, N)
    onehot = F.one_hot(assign, k).to(inputs.dtype)  # (B, N, K)
    count = onehot.sum(1)[..., None].clamp_min(1.0)  # (B, K, 1)
    return torch.einsum("bnk,bns->bks", onehot, inputs) / count


def build_initializer(kind: str, n_slots: int, dim: int) -> nn.Module:
    """'random' (Gaussian, Locatello et al.) or 'learned' (per-slot queries, BO-QSA); 'kmeans'
    has no parameters (the model calls `kmeans_init` on each frame's features) and builds the
    learned queries, unused, so that checkpoints keep one layout."""
    if kind == "random":
        return RandomInit(n_slots, dim)
    if kind in ("learned", "kmeans"):
        return LearnedInit(n_slots, dim)
    raise InputError(f"unknown slot init {kind!r}; known: kmeans, learned, random")


class SlotAttention(nn.Module):
    """Iterative attention with competition among slots.

    Args:
        inp_dim: D, the input feature dim.
        slot_dim: S.
        kvq_dim: dim of keys, queries and values (S when None).
        hidden_dim: hidden width of the residual MLP (4 S when None).
        iters: iterations per call.
        eps: added to the attention before renormalising over inputs.
        straight_through: BO-QSA's gradient path from the last iteration to the initial slots.
        use_mlp: the residual MLP after the GRU (VIDEOSAUR's video models leave it out).
        norm_hidden: the GRU's hidden state is the LayerNormed slots, as in VIDEOSAUR's code
            (also its DINOSAUR); False feeds the raw slots, as OCL's DINOSAUR does.
    """

    def __init__(
        self,
        inp_dim: int,
        slot_dim: int,
        kvq_dim: int | None = None,
        hidden_dim: int | None = None,
        iters: int = 3,
        eps: float = 1e-8,
        straight_through: bool = False,
        use_mlp: bool = True,
        norm_hidden: bool = False,
    ) -> None:
        super().__init__()
        if iters < 1:
            raise InputError(f"iters must be >= 1, got {iters}")
        kvq_dim = kvq_dim or slot_dim
        self.to_q = nn.Linear(slot_dim, kvq_dim, bias=False)
        self.to_k = nn.Linear(inp_dim, kvq_dim, bias=False)
        self.to_v = nn.Linear(inp_dim, kvq_dim, bias=False)
        self.gru = nn.GRUCell(kvq_dim, slot_dim)
        self.mlp = (
            MLP(slot_dim, slot_dim, (hidden_dim or 4 * slot_dim,), layer_norm=True, residual=True)
            if use_mlp
            else nn.Identity()
        )
        self.norm_features = nn.LayerNorm(inp_dim)
        self.norm_slots = nn.LayerNorm(slot_dim)
        self.iters, self.eps, self.straight_through = iters, eps, straight_through
        self.norm_hidden = norm_hidden
        self.scale = kvq_dim**-0.5

    def step(
        self, slots: torch.Tensor, keys: torch.Tensor, values: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One iteration: (B, K, S), (B, N, C) x2 -> new slots (B, K, S), attention (B, K, N)."""
        normed = self.norm_slots(slots)
        queries = self.to_q(normed)
        logits = torch.einsum("bkc,bnc->bkn", queries, keys) * self.scale
        attn = logits.softmax(dim=1)  # competition: each input distributes itself over slots
        weights = attn + self.eps
        weights = weights / weights.sum(dim=-1, keepdim=True)  # weighted mean over inputs
        updates = torch.einsum("bkn,bnc->bkc", weights, values)
        b, k, s = slots.shape
        hidden = normed if self.norm_hidden else slots
        slots = self.gru(updates.reshape(b * k, -1), hidden.reshape(b * k, s)).reshape(b, k, s)
        return self.mlp(slots), attn

    def forward(
        self, init: torch.Tensor, features: torch.Tensor, iters: int | None = None
    ) -> dict[str, torch.Tensor]:
        """(B, K, S) initial slots, (B, N, D) features -> {slots: (B, K, S), masks: (B, K, N)}."""
        features = self.norm_features(features)
        keys, values = self.to_k(features), self.to_v(features)
        slots, n = init, iters or self.iters
        attn = None
        for i in range(n):
            if self.straight_through and i == n - 1:
                slots = slots.detach() + init - init.detach()
            slots, attn = self.step(slots, keys, values)
        return {"slots": slots, "masks": attn}
