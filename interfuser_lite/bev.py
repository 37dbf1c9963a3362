"""LiDAR points -> the 3-channel bird's-eye-view histogram (docs/DESIGN.md section 2).

The BEV grid is defined here, once, for everything downstream (preprocess, labels
figures, viz). Frames: points are in the ego frame of `world/geometry.py` (origin at
the ego vehicle's centre on the ground, x forward, y left, z up, metres), so z = 0 is
the road surface.

Image layout of the grid (as an image: rows top to bottom, columns left to right):
- row 0 is the far edge (`ahead_m` in front of the ego origin), the last row ends at
  the ego origin (or `behind_m` behind it);
- column 0 is the left edge (`half_width_m` to the left), the last column the right edge.
Cells are square (`cell_m` on both axes). The reference implementation inherits a bug
from TransFuser where lateral cells are twice as wide as longitudinal ones; we don't.

Cell of a point (x, y):  row = floor((ahead_m - x) / cell_m),
                          col = floor((half_width_m - y) / cell_m),
kept when 0 <= row < H and 0 <= col < W. So a cell includes its far/left edge and
excludes its near/right edge.

Channels (default, as in the reference implementation): [points with z <= split,
points with z > split, both]. The below and above counts are each clipped at `clip`
and divided by `clip`, so they lie in [0, 1]; the third channel is their sum, in [0, 2].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AHEAD_M = 28.0        # [m] range covered in front of the ego origin
BEHIND_M = 0.0        # [m] range covered behind it (0: the paper's forward-only grid)
HALF_WIDTH_M = 14.0   # [m] lateral range to each side
CELL_M = 0.25         # [m] square cell side (lite preset; the paper's 224 grid uses 0.125)
SPLIT_HEIGHT_M = 0.2  # [m] above the ground: below = road returns, above = obstacles
CLIP = 5.0            # [points] count per cell at which a channel saturates
CHANNELS = ("below", "above", "all")  # the channel set; any subset or order of these names
_KNOWN_CHANNELS = ("below", "above", "all")


@dataclass(frozen=True)
class BevGrid:
    """A square-celled BEV grid in the ego frame (see the module docstring for the layout)."""

    ahead_m: float = AHEAD_M
    half_width_m: float = HALF_WIDTH_M
    cell_m: float = CELL_M
    behind_m: float = BEHIND_M

    def __post_init__(self) -> None:
        if not self.cell_m > 0:
            raise ValueError(f"BevGrid.cell_m must be > 0, got {self.cell_m}")
        if not self.ahead_m + self.behind_m > 0 or not self.half_width_m > 0:
            raise ValueError(
                f"BevGrid needs ahead_m + behind_m > 0 and half_width_m > 0, got "
                f"ahead_m={self.ahead_m}, behind_m={self.behind_m}, half_width_m={self.half_width_m}"
            )
        for name, extent in (("ahead_m + behind_m", self.ahead_m + self.behind_m),
                             ("2 * half_width_m", 2 * self.half_width_m)):
            n = extent / self.cell_m
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"BevGrid: {name} = {extent} m is not a whole number of "
                                 f"{self.cell_m} m cells; pick a cell size that divides it")

    @property
    def height(self) -> int:
        """H: number of rows (longitudinal cells)."""
        return int(round((self.ahead_m + self.behind_m) / self.cell_m))

    @property
    def width(self) -> int:
        """W: number of columns (lateral cells)."""
        return int(round(2.0 * self.half_width_m / self.cell_m))

    @property
    def shape(self) -> tuple[int, int]:
        return self.height, self.width

    def cell_of(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Ego-frame (x, y) [m] -> integer (row, col), possibly outside the grid.

        Use `inside(row, col)` to mask points that fall outside.
        """
        row = np.floor((self.ahead_m - np.asarray(x, dtype=np.float64)) / self.cell_m).astype(np.int64)
        col = np.floor((self.half_width_m - np.asarray(y, dtype=np.float64)) / self.cell_m).astype(np.int64)
        return row, col

    def inside(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        """Boolean mask: (row, col) lies on the grid."""
        return (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)

    def centre_of(self, row: np.ndarray | float, col: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) -> ego-frame (x, y) [m] of the cell centre."""
        x = self.ahead_m - (np.asarray(row, dtype=np.float64) + 0.5) * self.cell_m
        y = self.half_width_m - (np.asarray(col, dtype=np.float64) + 0.5) * self.cell_m
        return x, y

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """matplotlib `imshow(..., extent=grid.extent)` in (lateral-right, forward) metres:
        (left, right, bottom, top) = (-half_width, +half_width, -behind, ahead), so an
        image plot shows the BEV as seen from above with x forward pointing up and the
        horizontal axis measuring metres to the right."""
        return (-self.half_width_m, self.half_width_m, -self.behind_m, self.ahead_m)


def _check_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(
            f"points must be an (N, >=3) array of ego-frame (x, y, z[, intensity]) in metres; "
            f"got shape {points.shape}"
        )
    return points


def bev_counts(points: np.ndarray, grid: BevGrid | None = None,
               split_height_m: float = SPLIT_HEIGHT_M) -> np.ndarray:
    """Raw per-cell point counts below and above the split height.

    points: (N, >=3) [m], ego frame (columns x, y, z, ...). Returns (2, H, W) int32:
    channel 0 counts points with z <= split_height_m, channel 1 those with z > it.
    One np.bincount over flattened cell indices: O(N), no per-cell Python.
    """
    grid = grid or BevGrid()
    points = _check_points(points)
    H, W = grid.shape
    # Fractional cell coordinates in float64 (exact for the usual power-of-two cells).
    r = (grid.ahead_m - points[:, 0].astype(np.float64)) / grid.cell_m
    c = (grid.half_width_m - points[:, 1].astype(np.float64)) / grid.cell_m
    # A NaN x or y fails these comparisons and is dropped; a NaN z must be dropped too (it would
    # otherwise count as "below", since NaN > split is False).
    keep = np.flatnonzero((r >= 0) & (r < H) & (c >= 0) & (c < W) & ~np.isnan(points[:, 2]))
    # Compare z in the points' own precision, so a float32 z of 0.2 counts as "at" a 0.2 split.
    z = points[keep, 2]
    above = z > np.asarray(split_height_m, dtype=z.dtype if z.dtype.kind == "f" else np.float64)
    # Flattened index into a (2, H, W) array: channel * H*W + row * W + col (truncation is
    # floor here because the kept r, c are >= 0).
    flat = r[keep].astype(np.intp) * W + c[keep].astype(np.intp) + above * (H * W)
    counts = np.bincount(flat, minlength=2 * H * W)
    return counts.reshape(2, H, W).astype(np.int32)


def counts_to_histogram(counts: np.ndarray, clip: float = CLIP,
                        channels: tuple[str, ...] = CHANNELS) -> np.ndarray:
    """(2, H, W) below/above counts -> (C, H, W) float32 normalised channels.

    below, above = min(count, clip) / clip, in [0, 1]; all = below + above, in [0, 2].
    """
    if not clip > 0:
        raise ValueError(f"clip must be > 0 points, got {clip}")
    counts = np.asarray(counts)
    if counts.ndim != 3 or counts.shape[0] != 2:
        raise ValueError(f"counts must be (2, H, W) [below, above]; got shape {counts.shape}")
    # float64 until the end, so that "all" is the correctly rounded sum (as in the reference).
    norm = np.minimum(counts, clip) / float(clip)
    named = {"below": norm[0], "above": norm[1]}
    named["all"] = named["below"] + named["above"]
    unknown = [c for c in channels if c not in _KNOWN_CHANNELS]
    if unknown or not channels:
        raise ValueError(f"channels must be a non-empty sequence of {_KNOWN_CHANNELS}; got {channels!r}")
    return np.stack([named[c] for c in channels]).astype(np.float32)


def bev_histogram(points: np.ndarray, ahead_m: float = AHEAD_M, half_width_m: float = HALF_WIDTH_M,
                  cell_m: float = CELL_M, split_height_m: float = SPLIT_HEIGHT_M, clip: float = CLIP,
                  channels: tuple[str, ...] = CHANNELS, behind_m: float = BEHIND_M) -> np.ndarray:
    """The LiDAR BEV histogram of docs/DESIGN.md section 2.

    points: (N, >=3) [m], ego frame (x forward, y left, z up from the ground); extra
    columns (intensity) are ignored. Returns (C, H, W) float32 with C = len(channels),
    H = (ahead_m + behind_m) / cell_m, W = 2 * half_width_m / cell_m (112 x 112 by
    default). Default channels [below, above, all]: see the module docstring.
    An empty cloud gives all zeros.
    """
    grid = BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m, behind_m=behind_m)
    return counts_to_histogram(bev_counts(points, grid, split_height_m), clip=clip, channels=channels)


def bev_histogram_reference(points: np.ndarray, ahead_m: float = AHEAD_M, half_width_m: float = HALF_WIDTH_M,
                            cell_m: float = CELL_M, split_height_m: float = SPLIT_HEIGHT_M,
                            clip: float = CLIP, behind_m: float = BEHIND_M) -> np.ndarray:
    """The same histogram as one np.histogramdd call (readable, slow; to check and benchmark).

    Bins over (-x, -y, z) so that increasing bin index means row 0 at the far edge and
    column 0 at the left edge; histogramdd's bins are [lo, hi) like our floor, so the
    z edge sits just above the split to count z == split as "below".
    """
    points = _check_points(points)
    grid = BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m, behind_m=behind_m)
    H, W = grid.shape
    row_edges = -ahead_m + cell_m * np.arange(H + 1)
    col_edges = -half_width_m + cell_m * np.arange(W + 1)
    z_dtype = points.dtype if points.dtype.kind == "f" else np.float64
    split = np.asarray(split_height_m, dtype=z_dtype)
    z_edges = np.array([-np.inf, np.nextafter(split, np.asarray(np.inf, dtype=z_dtype)), np.inf])
    sample = np.stack([-points[:, 0].astype(np.float64), -points[:, 1].astype(np.float64),
                       points[:, 2].astype(np.float64)], axis=1)
    # histogramdd closes its last bin on the right; our floor() leaves a point exactly on
    # the near or right edge off the grid, so drop those to agree.
    sample = sample[(sample[:, 0] < row_edges[-1]) & (sample[:, 1] < col_edges[-1])]
    hist, _ = np.histogramdd(sample, bins=(row_edges, col_edges, z_edges))  # (H, W, 2)
    norm = np.minimum(hist, clip) / clip
    return np.stack([norm[..., 0], norm[..., 1], norm[..., 0] + norm[..., 1]]).astype(np.float32)
