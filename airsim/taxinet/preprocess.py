"""Image preprocessing of the controller networks: camera images (N, H, W, 3) uint8 -> network inputs.

TinyTaxiNet (as in the paper and NASA's TaxiNet code), for a 360x200 capture:

1. grayscale, 8-bit (ITU-R 601 luma ``0.299 R + 0.587 G + 0.114 B``, as PIL's ``convert("L")``);
2. crop rows 5-135 and columns 55-360 (end-exclusive: 130 x 305 px); for another capture
   size W x H the crop is scaled proportionally, ``rows round(5 H/200)..round(135 H/200)``,
   ``columns round(55 W/360)..W``;
3. resize to 256 x 128 (width x height) with ``cv2.INTER_AREA``, values in [0, 1];
4. reduce each 16 x 16 block to the mean of its 16 brightest pixels -> 8 x 16;
5. shift so the 128 values have mean 0.5, then clip to [0, 1]; flatten row-major -> (N, 128).

TaxiNet (the default, ``taxinet_features``) takes the same 8 x 16 image, unflattened to
(N, 1, 8, 16) for its small CNN.

The CNN variant keeps steps 1-3 at a larger size (``CNN_SIZE`` = 128 x 64), shifts each
image to mean 0.5 without clipping and returns (N, 1, 64, 128).
"""

from __future__ import annotations

import cv2
import numpy as np

from airsim.infra.errors import InputError

CAPTURE_SIZE = (360, 200)  # (width, height) the crop below is written for [px]
CROP_ROWS = (5, 135)  # [start, end) rows of the 360x200 capture
CROP_COLS = (55, 360)  # [start, end) columns of the 360x200 capture
TINY_SIZE = (256, 128)  # (width, height) of the resized crop for TinyTaxiNet
BLOCK_PX = 16  # side of the square blocks TinyTaxiNet reduces
BRIGHTEST = 16  # pixels averaged per block
TINY_FEATURES = (TINY_SIZE[1] // BLOCK_PX) * (TINY_SIZE[0] // BLOCK_PX)  # 8 * 16 = 128
TAXINET_SHAPE = (TINY_SIZE[1] // BLOCK_PX, TINY_SIZE[0] // BLOCK_PX)  # (height, width) = (8, 16)
CNN_SIZE = (128, 64)  # (width, height) of the CNN's grayscale input


def _check_images(images: np.ndarray) -> np.ndarray:
    arr = np.asarray(images)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
        raise InputError(
            f"`images` must be uint8 RGB of shape (N, H, W, 3); got {arr.dtype} of shape {arr.shape}."
        )
    return arr


def crop_box(width: int, height: int) -> tuple[slice, slice]:
    """(rows, columns) of the TaxiNet crop in a ``width`` x ``height`` capture, scaled from 360x200."""
    sx, sy = width / CAPTURE_SIZE[0], height / CAPTURE_SIZE[1]
    r0, r1 = (int(v * sy + 0.5) for v in CROP_ROWS)
    c0, c1 = (int(v * sx + 0.5) for v in CROP_COLS)
    if r1 - r0 < 1 or c1 - c0 < 1:
        raise InputError(f"`images` must be large enough to crop; got {width}x{height} px.")
    return slice(r0, r1), slice(c0, c1)


def crop_gray(images: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Grayscale crops resized to ``size = (width, height)`` by area interpolation: (N, height, width) float32 in [0, 1]."""
    arr = _check_images(images)
    rows, cols = crop_box(arr.shape[2], arr.shape[1])
    out = np.empty((len(arr), size[1], size[0]), np.float32)
    for i, img in enumerate(arr):
        gray = cv2.cvtColor(np.ascontiguousarray(img[rows, cols]), cv2.COLOR_RGB2GRAY)  # (h, w) uint8
        out[i] = cv2.resize(gray.astype(np.float32) * np.float32(1 / 255), size, interpolation=cv2.INTER_AREA)
    return out


def brightest_block_means(gray: np.ndarray, block: int = BLOCK_PX, k: int = BRIGHTEST) -> np.ndarray:
    """Mean of the ``k`` brightest pixels of each ``block`` x ``block`` tile: (N, H, W) -> (N, H/block, W/block)."""
    n, h, w = gray.shape
    if h % block or w % block or not 1 <= k <= block * block:
        raise InputError(
            f"`gray` must tile into {block}x{block} blocks with k <= {block * block}; got {h}x{w}, k={k}."
        )
    tiles = gray.reshape(n, h // block, block, w // block, block).transpose(0, 1, 3, 2, 4)  # (N, 8, 16, b, b)
    tiles = tiles.reshape(n, h // block, w // block, block * block)  # (N, 8, 16, b*b)
    top = np.partition(tiles, block * block - k, axis=-1)[..., block * block - k :]  # (N, 8, 16, k)
    return top.mean(axis=-1, dtype=np.float64).astype(np.float32)


def tiny_features(images: np.ndarray) -> np.ndarray:
    """TinyTaxiNet inputs of camera images: (N, H, W, 3) uint8 -> (N, 128) float32 in [0, 1]."""
    gray = crop_gray(images, TINY_SIZE)  # (N, 128, 256)
    blocks = brightest_block_means(gray).reshape(len(gray), -1)  # (N, 128)
    blocks = blocks - blocks.mean(axis=1, keepdims=True) + np.float32(0.5)
    return np.clip(blocks, 0.0, 1.0).astype(np.float32)


def taxinet_features(images: np.ndarray) -> np.ndarray:
    """TaxiNet inputs of camera images: the TinyTaxiNet 8 x 16 image, (N, H, W, 3) uint8 -> (N, 1, 8, 16) float32."""
    return tiny_features(images).reshape(-1, 1, *TAXINET_SHAPE)


def cnn_features(images: np.ndarray) -> np.ndarray:
    """CNN inputs of camera images: (N, H, W, 3) uint8 -> (N, 1, 64, 128) float32, each image shifted to mean 0.5."""
    gray = crop_gray(images, CNN_SIZE)  # (N, 64, 128)
    gray = gray - gray.mean(axis=(1, 2), keepdims=True) + np.float32(0.5)
    return gray[:, None].astype(np.float32)
