"""HSV colour segmentation: threshold, morphological opening, connected components."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.config import HsvRange


@dataclass(frozen=True)
class Blob:
    """One connected component of a colour mask.

    `mask` (h, w) bool covers the component's bounding box `bbox` = (x, y, w, h) in image
    pixels, whose top-left pixel is (`x0`, `y0`); `area` is its pixel count.
    """

    color: str
    x0: int
    y0: int
    mask: np.ndarray
    bbox: tuple[int, int, int, int]
    area: int


def to_hsv(color_bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 HSV (OpenCV scale) of a BGR image."""
    return cv2.cvtColor(color_bgr, cv2.COLOR_BGR2HSV)


def color_mask(hsv: np.ndarray, ranges: tuple[HsvRange, ...]) -> np.ndarray:
    """(H, W) uint8 mask (255 = in colour) of pixels inside any of the inclusive HSV `ranges`."""
    mask = None
    for r in ranges:
        m = cv2.inRange(hsv, np.array(r[:3], np.uint8), np.array(r[3:], np.uint8))
        mask = m if mask is None else cv2.bitwise_or(mask, m)
    return mask if mask is not None else np.zeros(hsv.shape[:2], np.uint8)


def open_mask(mask: np.ndarray, kernel: int) -> np.ndarray:
    """Morphological opening of `mask` with a `kernel` x `kernel` square (1: unchanged)."""
    if kernel <= 1:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel, kernel))
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)


def find_blobs(mask: np.ndarray, color: str, min_area: int) -> list[Blob]:
    """8-connected components of `mask` with at least `min_area` pixels, largest first."""
    bx, by, bw, bh = cv2.boundingRect(mask)  # label only the part holding any colour
    if bw == 0:
        return []
    _, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask[by:by + bh, bx:bx + bw], 8, cv2.CV_32S, cv2.CCL_GRANA)
    blobs = []
    for i in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1:
        x, y, w, h, area = (int(s) for s in stats[i])
        if area < min_area:
            break
        roi = labels[y:y + h, x:x + w] == i
        blobs.append(Blob(color, bx + x, by + y, roi, (bx + x, by + y, w, h), area))
    return blobs
