"""The released checkpoints at their real sizes: fake files with the exact key names and shapes of
`videosaur-ytvis-dinov2-518/videosaur_dinov2.ckpt` (518 px, 1,369 patches, slot dim 128), of
the DINOSAUR COCO DINOv2 release (a 518 px ViT run at 224 px, 256 patches) and of the DINO v1
VIDEOSAUR `videosaur-ytvis.ckpt` (ViT-B/16 at 224 px, 196 patches), as listed in
docs/slots-official.md section 7, load through the registered encoders and give masks on a
rendered MetaWorld frame at the released resolution.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.encoders.base import EncoderOptions
from pipeline.envs.base import RenderSettings
from pipeline.envs.metaworld import MetaWorldEnv
from pipeline.zoo import build_encoder
from tests.slots.test_released import block, linear, norm

D = 768  # ViT-B width


def vit_state(
    prefix: str, arch: str = "vit_base_patch14_dinov2", size: int = 518
) -> dict[str, torch.Tensor]:
    """A timm ViT-B (DINOv2 /14 at its native 518 px, or DINO /16 at 224), cut after its last
    block (no final norm)."""
    import timm

    torch.manual_seed(0)
    vit = timm.create_model(arch, pretrained=False, img_size=size, num_classes=0)
    return {f"{prefix}{k}": v for k, v in vit.state_dict().items() if not k.startswith("norm.")}


def videosaur_ytvis_dinov2() -> dict[str, torch.Tensor]:
    return videosaur_ytvis(vit_state("encoder.module.backbone.model."), 128, 1369)


def videosaur_ytvis_dino() -> dict[str, torch.Tensor]:
    """`videosaur-ytvis.ckpt`: DINO ViT-B/16 at 224 px (196 patches) with its config's slot dim 64
    and feed-forward widths 4 x 64 (docs/slots-official.md section 7.2)."""
    backbone = vit_state("encoder.module.backbone.model.", "vit_base_patch16_224", 224)
    return videosaur_ytvis(backbone, 64, 196)


def videosaur_ytvis(backbone: dict[str, torch.Tensor], s: int, n: int) -> dict[str, torch.Tensor]:
    """The released VIDEOSAUR YT-VIS layout: slot dim `s`, `n` patches, `backbone` keys."""
    dec = "decoder.module"
    return {
        "initializer.mean": torch.zeros(1, 1, s),
        "initializer.log_std": torch.full((1, 1, s), -1.0),
        **backbone,
        **norm("encoder.module.output_transform.layers.0", D),
        **linear("encoder.module.output_transform.layers.1", 1536, D),
        **linear("encoder.module.output_transform.layers.3", s, 1536),
        **{f"processor.module.corrector.{m}.weight": torch.randn(s, s) * 0.1
           for m in ("to_q", "to_k", "to_v")},  # fmt: skip
        "processor.module.corrector.gru.weight_ih": torch.randn(3 * s, s) * 0.1,
        "processor.module.corrector.gru.weight_hh": torch.randn(3 * s, s) * 0.1,
        "processor.module.corrector.gru.bias_ih": torch.zeros(3 * s),
        "processor.module.corrector.gru.bias_hh": torch.zeros(3 * s),
        **norm("processor.module.corrector.norm_features", s),
        **norm("processor.module.corrector.norm_slots", s),
        **block("processor.module.predictor.blocks.0", s, 4 * s),
        **{k: v for i in range(3)
           for k, v in block(f"{dec}.allocator.blocks.{i}", s, 4 * s).items()},  # fmt: skip
        f"{dec}.to_q.weight": torch.randn(s, s) * 0.1,
        f"{dec}.to_k.weight": torch.randn(s, s) * 0.1,
        **norm(f"{dec}.norm_k", s),
        **norm(f"{dec}.norm_q", s),
        **norm(f"{dec}.norm_memory", s),
        f"{dec}.pos_emb": torch.randn(1, n, s) * 0.1,
        **linear(f"{dec}.renderer.layers.0", 1024, s),
        **linear(f"{dec}.renderer.layers.2", 1024, 1024),
        **linear(f"{dec}.renderer.layers.4", 1024, 1024),
        **linear(f"{dec}.output_transform", D + n, 1024),
    }


def dinosaur_coco_dinov2() -> dict[str, torch.Tensor]:
    s = 256
    return {
        "initializer.mean": torch.zeros(1, 1, s),
        "initializer.log_std": torch.full((1, 1, s), -1.0),
        **vit_state("encoder.backbone.model."),
        **norm("encoder.output_transform.layers.0", D),
        **linear("encoder.output_transform.layers.1", 1536, D),
        **linear("encoder.output_transform.layers.3", s, 1536),
        **{f"processor.corrector.{m}.weight": torch.randn(s, s) * 0.1
           for m in ("to_q", "to_k", "to_v")},  # fmt: skip
        "processor.corrector.gru.weight_ih": torch.randn(3 * s, s) * 0.1,
        "processor.corrector.gru.weight_hh": torch.randn(3 * s, s) * 0.1,
        "processor.corrector.gru.bias_ih": torch.zeros(3 * s),
        "processor.corrector.gru.bias_hh": torch.zeros(3 * s),
        **norm("processor.corrector.norm_features", s),
        **norm("processor.corrector.norm_slots", s),
        **norm("processor.corrector.mlp.layers.0", s),
        **linear("processor.corrector.mlp.layers.1", 1024, s),
        **linear("processor.corrector.mlp.layers.3", s, 1024),
        **linear("decoder.mlp.layers.0", 2048, s),
        **linear("decoder.mlp.layers.2", 2048, 2048),
        **linear("decoder.mlp.layers.4", 2048, 2048),
        **linear("decoder.mlp.layers.6", D + 1, 2048),
        "decoder.pos_emb": torch.randn(1, 1, 256, s) * 0.1,
    }


RELEASES = {  # name -> (state, encoder, slots, grid, image size)
    "videosaur_ytvis_dinov2_518": (videosaur_ytvis_dinov2, "videosaur_dinov2", 7, 37, 518),
    "dinosaur_coco_dinov2": (dinosaur_coco_dinov2, "dinosaur_dinov2", 7, 16, 224),
    "videosaur_ytvis_dino": (videosaur_ytvis_dino, "videosaur_dino", 7, 14, 224),
}


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    env = MetaWorldEnv("drawer-open", RenderSettings(("corner2",), 128, 128, "fast"))
    env.reset(0)
    shot = env.render()["corner2"]
    env.close()
    return shot[None]


def test_the_fake_matches_the_published_tensor_count():
    """256 tensors, 93,530,201 elements: the published count of the real VIDEOSAUR file."""
    state = videosaur_ytvis_dinov2()
    assert len(state) == 256
    assert sum(v.numel() for v in state.values()) == 93_530_201


@pytest.mark.parametrize("release", RELEASES)
def test_a_release_loads_at_its_own_size_and_gives_masks(release, frame, tmp_path):
    make, name, slots, grid, size = RELEASES[release]
    state = make()
    path = tmp_path / f"{release}.ckpt"
    torch.save({"epoch": 1, "global_step": 10, "state_dict": state}, path)
    encoder = build_encoder(name, EncoderOptions(extra={"checkpoint": str(path), "slots": slots}))
    vit = encoder.backbone.network.vit
    assert isinstance(vit.norm, torch.nn.Identity)  # the last block's output, as released
    grouper = encoder.model.corrector if name.startswith("videosaur") else encoder.model.grouper
    assert grouper.norm_hidden  # VIDEOSAUR's slot attention: the GRU gets the normed slots
    assert encoder.backbone.preprocess.crop == size and encoder.mask_shape == (slots, grid, grid)
    video = name.startswith("videosaur")
    prefix = "encoder.module.backbone.model." if video else "encoder.backbone.model."
    released = state[f"{prefix}blocks.11.attn.qkv.weight"]
    assert torch.equal(vit.blocks[11].attn.qkv.weight, released)
    assert vit.pos_embed.shape == (1, 1 + grid * grid, D)  # 518 px kept, or resampled to 224
    encoder.reset(1)
    tokens, masks = encoder.encode_with_masks(frame)
    assert masks.shape == (1, slots, grid, grid)
    np.testing.assert_allclose(masks.sum(1), 1.0, atol=1e-4)
    assert tokens.shape == (1, *encoder.token_shape) and np.isfinite(tokens).all()
