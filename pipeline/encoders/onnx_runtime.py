"""A frozen network run by ONNX Runtime on the CPU, the torch module kept for everything else.

ONNX Runtime fuses what torch runs op by op in eager mode (a convolution with its activation and
its "same" padding) and keeps convolution weights pre-packed for the CPU: EfficientNet-Lite0 runs
1.2 to 2.6 times faster on a 2-core CPU than in torch (more at small batches), to within 1e-4
of torch's output. The graph is exported once per architecture and input size
(`torch.onnx.export`, about 10 s for Lite0) and cached under `$MANIREP_CACHE` (default
`~/.cache/manirep`)/onnx; each network then writes its own weights into the graph's
initializers by name, so random-init and loaded networks share one export. Every new session
is checked against the torch module on a probe batch before use. Anything but float32 on the
CPU (a GPU, bfloat16 autocast) runs the torch module.
Shape legend: B frames, 3 colour channels, S input size.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import os
import sys
import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from pipeline.errors import InputError, RunFailed

Runtime = Literal["onnxruntime", "torch"]
RUNTIMES: tuple[str, ...] = ("onnxruntime", "torch")
OPSET = 18
TOLERANCE = 1e-3  # max |onnx - torch| on the probe batch, relative to max(1, max |torch|)
FORMAT = 2  # bump when the export changes, so that cached graphs are redone


def check_runtime(runtime: str) -> None:
    """An unknown runtime is an error naming the known ones."""
    if runtime not in RUNTIMES:
        raise InputError(f"unknown encoder runtime {runtime!r}; known: {', '.join(RUNTIMES)}")


def cache_dir() -> Path:
    """Where exported graphs are kept."""
    root = os.environ.get("MANIREP_CACHE") or Path.home() / ".cache" / "manirep"
    return Path(root) / "onnx"


def graph_key(network: nn.Module, size: int) -> str:
    """What an exported graph depends on: the module tree, the names and shapes of its tensors,
    the input size and the exporter's version (not the weights' values)."""
    tensors = [(k, tuple(v.shape), str(v.dtype)) for k, v in network.state_dict().items()]
    text = f"{FORMAT}|{OPSET}|{torch.__version__}|{size}|{network!r}|{tensors}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _template(network: nn.Module) -> nn.Module:
    """A copy of `network` whose float tensors hold seeded values away from 0 and 1, so that the
    exporter's graph optimiser cannot drop or fold a tensor for its value (a zero bias of a
    random-init network) and any network's weights can be written into the graph."""
    template = copy.deepcopy(network)
    draw = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for tensor in [*template.parameters(), *template.buffers()]:
            if tensor.is_floating_point():
                tensor.copy_(torch.rand(tensor.shape, generator=draw) * 0.1 + 0.01)
    return template


def _export(network: nn.Module, size: int) -> bytes:
    """The network's ONNX graph for (B, 3, size, size) float32 input, B dynamic."""
    network, example = _template(network), torch.zeros(2, 3, size, size)
    batch = torch.export.Dim("batch", min=1, max=65536)
    quiet = io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stdout(quiet):
        warnings.simplefilter("ignore")
        program = torch.onnx.export(network, (example,), dynamo=True, opset_version=OPSET,
                                    dynamic_shapes=({0: batch},), optimize=True,
                                    verbose=False)  # fmt: skip
    return program.model_proto.SerializeToString()


def cached_graph(network: nn.Module, size: int, again: bool = False) -> bytes:
    """The exported graph of `network`'s architecture at `size`, from the cache or exported now
    (written atomically, so that processes exporting at once do not see half a file); `again`
    exports it anew over the cached file."""
    path = cache_dir() / f"{type(network).__name__}-{size}-{graph_key(network, size)}.onnx"
    if path.is_file() and not again:
        return path.read_bytes()
    print(f"exporting {type(network).__name__} at {size} px to ONNX (once per machine)...",
          file=sys.stderr)  # fmt: skip
    graph = _export(network, size)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    partial.write_bytes(graph)
    os.replace(partial, path)
    return graph


def with_weights(graph: bytes, network: nn.Module) -> bytes:
    """`graph` with each tensor of `network`'s state dict written into the initializer of the
    same name (one of another shape is an error). Tensors the graph does not read (a classifier
    after the pooled features) have none; the session's check against torch catches any weight
    the export folded into another constant."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load_from_string(graph)
    state = {k: v.detach().cpu().numpy() for k, v in network.state_dict().items()}
    for init in model.graph.initializer:
        if init.name in state:
            value = state[init.name]
            if tuple(init.dims) != value.shape:
                raise RunFailed(f"ONNX initializer {init.name} is {tuple(init.dims)}, the "
                                f"network's tensor {value.shape}")  # fmt: skip
            init.CopyFrom(numpy_helper.from_array(np.ascontiguousarray(value), init.name))
    return model.SerializeToString()


class OnnxRuntimeNetwork(nn.Module):
    """`inner` (B, 3, S, S) -> its output, through an ONNX Runtime session on the CPU in float32,
    through `inner` itself otherwise. The session uses torch's current thread count and does not
    spin between calls (the env workers of an evaluation need the cores meanwhile)."""

    def __init__(self, inner: nn.Module, size: int) -> None:
        super().__init__()
        self.inner = inner
        self.size = size
        self._session: Any = None
        self._threads = 0

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_session"], state["_threads"] = None, 0  # a session does not pickle
        return state

    def _new_session(self) -> Any:
        import onnxruntime as ort
        from google.protobuf.message import DecodeError

        options = ort.SessionOptions()
        options.intra_op_num_threads = self._threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.log_severity_level = 3
        try:
            graph = with_weights(cached_graph(self.inner, self.size), self.inner)
        except DecodeError:  # a cached file damaged on disk: export it again
            graph = with_weights(cached_graph(self.inner, self.size, again=True), self.inner)
        session = ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])
        self._check(session)
        return session

    def _check(self, session: Any) -> None:
        """The session agrees with the torch module on a seeded probe batch, or it is an error."""
        probe = torch.rand(2, 3, self.size, self.size, generator=torch.Generator().manual_seed(0))
        with torch.inference_mode():
            want = self.inner(probe).numpy()
        got = session.run(None, {session.get_inputs()[0].name: probe.numpy()})[0]
        gap = float(np.abs(got - want).max()) if got.shape == want.shape else float("inf")
        if not gap <= TOLERANCE * max(1.0, float(np.abs(want).max())):
            raise RunFailed(f"ONNX Runtime differs from torch by {gap:.2e} on "
                            f"{type(self.inner).__name__}; run this encoder with "
                            "`runtime: torch`")  # fmt: skip

    def session(self) -> Any:
        """The session for torch's current thread count (made, checked and kept on first use)."""
        threads = torch.get_num_threads()
        if self._session is None or threads != self._threads:
            self._threads = threads
            self._session = self._new_session()
        return self._session

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.device.type != "cpu" or x.dtype != torch.float32 or torch.is_autocast_enabled("cpu"):
            return self.inner(x)
        session = self.session()
        out = session.run(None, {session.get_inputs()[0].name: x.contiguous().numpy()})[0]
        return torch.from_numpy(out)


def on_runtime(network: nn.Module, runtime: str, size: int) -> nn.Module:
    """`network` as `runtime` runs it: itself for torch, wrapped for ONNX Runtime."""
    check_runtime(runtime)
    return network if runtime == "torch" else OnnxRuntimeNetwork(network, size)
