"""Weight loading against fake local caches, the offline error, and one real-weights check."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.encoders.base import EncoderOptions
from pipeline.encoders.weights import WeightsNotFound, WeightSource, resolve_weights, sha256_file
from pipeline.zoo import build_encoder

LITE0_SHA256 = "579344248a93e23026e6b78f1f6faf0bc1d282386f6c881cdbaacd49cabf77db"

FRAMES = np.random.default_rng(1).integers(0, 255, (1, 64, 64, 3), dtype=np.uint8)


@pytest.fixture
def caches(tmp_path, monkeypatch):
    """Empty torch hub and Hugging Face caches and home folder, offline."""
    import huggingface_hub.constants as hf

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(hf, "HF_HUB_CACHE", str(tmp_path / "hf"))
    return tmp_path


def hf_cache_file(root: Path, repo: str, filename: str) -> Path:
    """Where the Hugging Face hub keeps `filename` of `repo` (snapshot layout)."""
    base = root / "hf" / f"models--{repo.replace('/', '--')}"
    (base / "refs").mkdir(parents=True)
    (base / "refs" / "main").write_text("0" * 40)
    path = base / "snapshots" / ("0" * 40) / filename
    path.parent.mkdir(parents=True)
    return path


def same_outputs(name: str, reference, options: EncoderOptions | None = None) -> None:
    loaded = build_encoder(name, options or EncoderOptions())
    np.testing.assert_allclose(
        loaded.encode(FRAMES), reference.encode(FRAMES), rtol=1e-5, atol=1e-5
    )
    assert loaded.weights_sha256 != "random-init"


def test_resnet50_from_torch_hub_cache(caches):
    ref = build_encoder("resnet50", EncoderOptions(random_init=True))
    path = caches / "torch" / "hub" / "checkpoints" / "resnet50-0676ba61.pth"
    path.parent.mkdir(parents=True)
    renamed = _torchvision_keys(ref)
    renamed["fc.weight"], renamed["fc.bias"] = torch.zeros(1000, 2048), torch.zeros(1000)
    torch.save(renamed, path)
    same_outputs("resnet50", ref)
    assert build_encoder("resnet50").weights_sha256 == sha256_file(path)


def test_r3m_from_its_home_folder(caches):
    ref = build_encoder("r3m_resnet50", EncoderOptions(random_init=True))
    tv = __import__("torchvision").models.resnet50(weights=None)
    tv.load_state_dict({**tv.state_dict(), **_torchvision_keys(ref)})
    ckpt = {
        "r3m": {
            f"module.convnet.{k}": v for k, v in tv.state_dict().items() if not k.startswith("fc.")
        }
    }
    ckpt["r3m"]["module.lang_enc.weight"] = torch.zeros(1)
    path = caches / "home" / ".r3m" / "r3m_50" / "model.pt"
    path.parent.mkdir(parents=True)
    torch.save(ckpt, path)
    same_outputs("r3m_resnet50", ref)


def _torchvision_keys(encoder) -> dict:
    names = ["conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4"]
    out = {}
    for key, value in encoder.network.trunk.body.state_dict().items():
        index, rest = key.split(".", 1)
        out[f"{names[int(index)]}.{rest}"] = value
    return out


def test_dinov2_from_hf_cache(caches):
    from safetensors.torch import save_file

    ref = build_encoder("dinov2_vitb14", EncoderOptions(random_init=True))
    path = hf_cache_file(caches, "timm/vit_base_patch14_dinov2.lvd142m", "model.safetensors")
    save_file({k: v.contiguous() for k, v in ref.network.vit.state_dict().items()}, str(path))
    same_outputs("dinov2_vitb14", ref)


def test_dino_from_hf_cache(caches):
    from safetensors.torch import save_file

    ref = build_encoder("dino_vitb16_dense", EncoderOptions(random_init=True))
    path = hf_cache_file(caches, "timm/vit_base_patch16_224.dino", "model.safetensors")
    save_file({k: v.contiguous() for k, v in ref.network.vit.state_dict().items()}, str(path))
    same_outputs("dino_vitb16_dense", ref)


def test_vc1_from_explicit_path(caches):
    ref = build_encoder("vc1_base", EncoderOptions(random_init=True))
    path = caches / "vc1_vitb.pth"
    state = dict(ref.network.vit.state_dict())
    state["mask_token"] = torch.zeros(1, 1, 768)
    torch.save({"model": state}, path)
    same_outputs("vc1_base", ref, EncoderOptions(weights=str(path)))


def test_theia_backbone_from_hf_cache(caches):
    from safetensors.torch import save_file

    ref = build_encoder("theia_base_cdiv", EncoderOptions(random_init=True))
    tensors = {
        f"backbone.model.{k}": v.contiguous() for k, v in ref.network.vit.state_dict().items()
    }
    tensors["translator.heads.dinov2.weight"] = torch.zeros(2, 2)
    path = hf_cache_file(caches, "theaiinstitute/theia-base-patch16-224-cdiv", "model.safetensors")
    save_file(tensors, str(path))
    same_outputs("theia_base_cdiv", ref)


@pytest.mark.parametrize(
    "name",
    ["resnet50", "r3m_resnet50", "dinov2_vitb14", "dino_vitb16", "vc1_base", "theia_base_cdiv"],
)
def test_missing_weights_offline_fail_fast_and_say_how_to_fetch(caches, name):
    started = time.perf_counter()
    with pytest.raises(WeightsNotFound) as info:
        build_encoder(name)
    assert time.perf_counter() - started < 30  # building the architecture is most of it
    message = str(info.value)
    assert "not found (offline)" in message and "Fetch it" in message


def test_resolve_is_quick_when_offline(caches):
    source = WeightSource("thing", "thing.bin", fetch="get-thing", hf_repo="org/thing")
    started = time.perf_counter()
    with pytest.raises(WeightsNotFound, match="'thing.bin'.*get-thing"):
        resolve_weights(source)
    assert time.perf_counter() - started < 3


def test_explicit_path_that_does_not_exist(caches):
    with pytest.raises(WeightsNotFound, match="does not exist"):
        build_encoder("efficientnet_lite0", EncoderOptions(weights=str(caches / "nope.pth")))


def test_lite0_real_weights_classify_a_real_photo():
    """EfficientNet-Lite0's real ImageNet weights (from PyPI) name what is in a real photo.

    The photo is matplotlib's sample `grace_hopper.jpg` (a US Navy portrait, public domain), which
    ships in every matplotlib wheel; scrambling its pixels must take the prediction away.
    """
    import matplotlib.cbook
    from PIL import Image

    from pipeline.encoders.families.efficientnet_lite0 import lite0_backbone, lite0_preprocess

    model, sha = lite0_backbone(EncoderOptions())
    assert sha == LITE0_SHA256
    model.eval()
    preprocess = lite0_preprocess(224)
    with Image.open(matplotlib.cbook.get_sample_data("grace_hopper.jpg")) as photo:
        image = np.asarray(photo.convert("RGB"))

    def top(pixels: np.ndarray, k: int) -> list[int]:
        with torch.inference_mode():
            return model(preprocess(pixels[None]))[0].topk(k).indices.tolist()

    dress = {
        400,
        652,
        667,
        834,
        906,
    }  # academic gown, military uniform, mortarboard, suit, Windsor tie
    assert 652 in top(image, 3) and len(dress & set(top(image, 5))) >= 3
    rng = np.random.default_rng(0)
    scrambled = image.reshape(-1, 3)[rng.permutation(image.shape[0] * image.shape[1])]
    assert not dress & set(top(scrambled.reshape(image.shape), 5))
