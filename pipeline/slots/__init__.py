"""Object-centric models over frozen patch features: Slot Attention, DINOSAUR, VIDEOSAUR.

Roles, each a plain `nn.Module` returning a dict (as in VIDEOSAUR): initializer -> grouper
(`SlotAttention`) -> decoder (`MLPDecoder` | `SlotMixerDecoder`), with a `predictor` carrying slots
across frames in VIDEOSAUR. `train.py` fits them on cached backbone features of robot video
(`data.py`); `metrics.py` scores their masks against ground-truth segmentation (FG-ARI, mBO).
Shape legend: B batch, T time, N patches, D feature dim, K slots, S slot dim, h, w patch grid.
"""

SEGMENTATION_FILE = "segmentation.json"
"""A trained model's final held-out scores, in its checkpoint folder (pretrain writes them, the
report reads them)."""
