"""The options of a derivation, in one frozen dataclass (see :func:`pitchcal.annotations.derive` for each)."""

from __future__ import annotations

from dataclasses import dataclass

from pitchcal.pitch import SOCCERNET_PITCH, Pitch


@dataclass(frozen=True)
class DeriveOptions:
    """Everything :func:`pitchcal.annotations.derive` can be told; the defaults are the pipeline's.

    Attributes:
        width, height: the pixel frame (pixels are x·(W−1), y·(H−1)).
        margin: a keypoint farther than this outside the image is missing (px).
        pitch: the pitch model. The other fields are ``derive``'s keyword options of the same names.
    """

    width: int = 960
    height: int = 540
    margin: float = 3.0
    pitch: Pitch = SOCCERNET_PITCH
    remap: bool = True
    fill: bool = True
    conic_check: bool = True
    joint_conics: bool = True
    consistency_sigmas: float = 3.0
    reject_inconsistent: bool = True
    drop_outlier_class: bool = True
    fuse_conics: bool = True
    fuse_line_line: bool = False

    @property
    def image_wh(self) -> tuple[int, int]:
        """(W, H) px."""
        return self.width, self.height
