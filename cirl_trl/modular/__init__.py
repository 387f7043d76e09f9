"""The modular pipeline (MP) baseline: perception (segmentation) then rule-based control."""

from cirl_trl.modular.segmentation import (
    NUM_CLASSES,
    SegmentationNet,
    load_perception,
    predict_labels,
    save_perception,
)

__all__ = ["NUM_CLASSES", "SegmentationNet", "load_perception", "predict_labels",
           "save_perception"]
