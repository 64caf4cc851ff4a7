"""Every method the benchmark compares, behind one interface (:class:`PoseModel`).

Registered names (``build_method(name)``):

| name | what (paper) |
|---|---|
| ``cpm`` | CPM: one diffusion primitive per relation of the skill, composed at inference |
| ``primitive:<relation>`` | one of CPM's primitives alone (table 4) |
| ``cpm_6d`` | ablation: 6D rotation + translation, object frames, inference-time sum (table 3) |
| ``cpm_train_composed`` | ablation: SE(3) part frames, composed at training time (table 3) |
| ``cpm_direct_sum`` | ablation: CPM's primitives summed as the paper writes it, no pull-back (table 3) |
| ``pc_ddpm`` | PC-DDPM: the primitive network on whole-object clouds |
| ``part_aware_pc_ddpm`` | PC-DDPM with part masks as extra input channels |
| ``transformer_bc`` | Transformer-BC: encoder-decoder, autoregressive regression of the two poses |
| ``taxpose`` | TAX-Pose: soft correspondences + weighted SVD, one model per key pose |
| ``replay`` | reference, not in the paper: random training poses replayed in the test scene's object frames |

Modules are imported on first use, so ``method_names()`` needs no torch.
"""

from cpmlang.baselines.base import (
    PoseModel,
    build_method,
    method_class,
    method_names,
    register_method,
)

__all__ = ["PoseModel", "build_method", "method_class", "method_names", "register_method"]
