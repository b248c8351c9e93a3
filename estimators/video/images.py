"""The 8-bit images the labelling pipeline passes around, as OpenCV returns them.

OpenCV's type stubs give every image as ``cv2.typing.MatLike``, an array of any depth: the
depth a function returns follows its input at run time, which the stubs cannot say. The
pipeline reads 8-bit frames (a video, a grayscale background) and every OpenCV call it makes
keeps that depth, so its results are ``uint8`` arrays; this says so to the type checker.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from cv2.typing import MatLike


def uint8_image(image: MatLike) -> NDArray[np.uint8]:
    """``image`` (an OpenCV result from 8-bit input) as the ``uint8`` array it is; no copy."""
    return cast(NDArray[np.uint8], image)
