"""Ball detection in an RGB-D frame: colour segmentation, blobs, a sphere fit on the depth.

The pipeline, per colour class (one per distinct colour of the scene's spheres):

1. **Segmentation** in HSV (OpenCV's float conversion: hue in degrees, saturation and value in
   0..1). A pixel belongs to a class when its hue is within `hue_tolerance_deg` of the
   class's hue, its saturation at least `min_saturation` and its value at least `min_value`.
   Hue is what shading leaves alone: a diffuse surface under white light scales r, g, b
   together, and a highlight adds white; both keep the hue. The thresholds, from the
   scene's colours (`color_classes`):

   - hue tolerance: half the hue gap to the nearest other class, at most
     `MAX_HUE_TOLERANCE_DEG` (15 deg): neighbouring classes split the hue circle between
     them. CSS red (0 deg) and hotpink (330 deg) are 30 deg apart: 15 deg each.
   - saturation: at least half the class's own (red 1.0 -> 0.5, hotpink 0.59 -> 0.29), and
     classes below `MIN_CLASS_SATURATION` (0.25) are refused: they cannot be told from the
     white and grey ground and robot by colour. The ground's blue tiles (hue 217 deg,
     saturation 0.28) are far in hue from both scene colours.
   - value: at least `MIN_VALUE` (0.2); PyBullet's renderer keeps a lit colour at >= 0.6 of
     its value (ambient light), so this only drops near-black pixels whose hue is noise.

2. **Blobs**: 8-connected components of the class mask with at least `min_pixels` pixels.

3. **Centre and radius**: the blob's pixels are back-projected with their depth to points on
   the ball's near surface, and a sphere is fitted to them by least squares (the algebraic
   fit, refined by Gauss-Newton on the geometric distances). The fit uses every depth
   sample, needs no assumption about which pixel is the ball's centre, and still works when
   the fingers or the arm hide part of the ball. The alternative, the blob's apparent size
   with its depth, is quantised by the rim pixels (a ball 5 px in radius is +-10 % in
   radius per half pixel): it serves only as the fallback for blobs of fewer than
   `min_fit_pixels` pixels, too few for a fit. There the centre is the nearest surface point
   along the view ray through the blob's centroid, pushed back by the radius: the camera
   sees the ball's near surface.

   The radius comes out slightly small on rendered frames: PyBullet draws a sphere as a
   polyhedron inscribed in it (the errors: `docs/perception.md`).

4. **Plausibility**: a blob whose fitted radius is outside the class's `radius_range` (half
   the smallest to 1.5 times the largest radius of the scene's balls of that colour) or whose
   fit residual exceeds `MAX_RMS_FRACTION` (5 %) of its radius is not a ball: it is dropped,
   and the tracker coasts (what the residuals of balls, boxes and overlapping balls are:
   `docs/perception.md`).

`confidence` in [0, 1] is the visible fraction (pixels over the area of the projected
disc) times a fit quality 1 / (1 + (rms / (0.05 r))^2), halved for the fallback: a score to
rank and gate detections, not a probability.

Its cost per frame: `docs/perception.md`.
"""

from __future__ import annotations

import colorsys
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from sandbox.errors import ConfigError
from sandbox.perception.camera import Frame, PinholeCamera
from sandbox.scene import ObjectSpec

MAX_HUE_TOLERANCE_DEG = 15.0
MIN_HUE_GAP_DEG = 10.0  # classes closer in hue than this cannot be told apart
MIN_CLASS_SATURATION = 0.25
SATURATION_FRACTION = 0.5  # a pixel needs this fraction of its class's saturation
MIN_VALUE = 0.2
MAX_RMS_FRACTION = 0.05  # largest fit residual, as a fraction of the fitted radius
RADIUS_RANGE_FACTORS = (0.5, 1.5)  # plausible radii: these times the scene's smallest, largest
_GAUSS_NEWTON_ITERATIONS = 5
_RMS_SCALE = 0.05  # fit quality halves at an rms of this fraction of the radius

Method = Literal["sphere_fit", "silhouette"]


@dataclass(frozen=True)
class ColorClass:
    """One colour of ball and its HSV thresholds.

    Attributes:
        name: The CSS name of the colour (e.g. 'hotpink'), or '#rrggbb' when it has none.
        rgb: The scene's colour, in 0..1.
        hue_deg: Its hue [deg], in [0, 360).
        hue_tolerance_deg: Largest hue distance of a member pixel [deg].
        min_saturation: Smallest saturation of a member pixel, in 0..1.
        min_value: Smallest value of a member pixel, in 0..1.
        radius_range: (smallest, largest) plausible ball radius [m].
    """

    name: str
    rgb: tuple[float, float, float]
    hue_deg: float
    hue_tolerance_deg: float
    min_saturation: float
    min_value: float
    radius_range: tuple[float, float]

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """Member pixels of an HSV image.

        Args:
            hsv: (h, w, 3) float32 HSV image, hue in degrees, saturation and value in 0..1.

        Returns:
            (h, w) uint8 mask, 1 for a member pixel.
        """
        hue_distance = np.abs((hsv[..., 0] - self.hue_deg + 180.0) % 360.0 - 180.0)
        member = (
            (hue_distance <= self.hue_tolerance_deg)
            & (hsv[..., 1] >= self.min_saturation)
            & (hsv[..., 2] >= self.min_value)
        )
        return member.astype(np.uint8)


@dataclass(frozen=True, eq=False)
class Detection:
    """One ball seen in a frame.

    Attributes:
        color: Name of its `ColorClass`.
        center: (3,) centre in the world [m].
        radius: Radius [m].
        pixels: Size of its blob [px].
        confidence: Score in [0, 1] (see the module docstring).
        method: 'sphere_fit', or 'silhouette' for the fallback.
        rms: Root-mean-square distance of the surface points from the sphere [m].
        pixel: (2,) the blob's centroid (column, row) [px].
    """

    color: str
    center: np.ndarray
    radius: float
    pixels: int
    confidence: float
    method: Method
    rms: float
    pixel: np.ndarray


def color_name(rgb: Sequence[float]) -> str:
    """The CSS name of a colour (the first alphabetically when several share it), or its hex.

    Args:
        rgb: (3,) colour in 0..1.
    """
    hex_ = "#{:02x}{:02x}{:02x}".format(*(round(255 * float(c)) for c in rgb))
    return _css_names().get(hex_, hex_)


@functools.cache
def _css_names() -> dict[str, str]:
    import matplotlib.colors  # the scene's own table of CSS colours

    names: dict[str, str] = {}
    for name in sorted(matplotlib.colors.CSS4_COLORS):
        hex_ = matplotlib.colors.CSS4_COLORS[name]
        # matplotlib types the table's values as any colour; they are hex strings
        names.setdefault(hex_.lower(), name)  # type: ignore[union-attr]
    return names


def color_classes(objects: Sequence[ObjectSpec]) -> tuple[ColorClass, ...]:
    """The colour classes of a scene's balls, with their thresholds (see the module docstring).

    Args:
        objects: The scene's objects; its spheres define the classes, one per distinct colour,
            in scene order.

    Returns:
        The classes; empty when the scene has no sphere.

    Raises:
        ConfigError: When a ball's colour is too grey to segment, or two colours are too close
            in hue to tell apart.
    """
    by_color: dict[tuple[float, float, float], list[ObjectSpec]] = {}
    for spec in objects:
        if spec.shape == "sphere":
            r, g, b = spec.color
            by_color.setdefault((float(r), float(g), float(b)), []).append(spec)
    hues = {}
    for rgb, balls in by_color.items():
        hue, saturation, _ = colorsys.rgb_to_hsv(*rgb)
        if saturation < MIN_CLASS_SATURATION:
            raise ConfigError(
                f"ball {balls[0].name!r} has colour {color_name(rgb)} of saturation"
                f" {saturation:.2f}; the camera tells balls by colour and needs a saturation"
                f" >= {MIN_CLASS_SATURATION} (a colour unlike the white and grey ground and robot)"
            )
        hues[rgb] = 360.0 * hue
    classes = []
    for rgb, balls in by_color.items():
        gaps = [_hue_distance(hues[rgb], hue) for other, hue in hues.items() if other != rgb]
        gap = min(gaps, default=math.inf)
        if gap < MIN_HUE_GAP_DEG:
            other = next(
                o for o, h in hues.items() if o != rgb and _hue_distance(hues[rgb], h) == gap
            )
            raise ConfigError(
                f"ball colours {color_name(rgb)} and {color_name(other)} are {gap:.1f} deg apart"
                f" in hue; the camera needs >= {MIN_HUE_GAP_DEG} deg to tell them apart"
            )
        _, saturation, _ = colorsys.rgb_to_hsv(*rgb)
        radii = []
        for ball in balls:
            assert ball.radius is not None  # the scene loader requires it of a sphere
            radii.append(float(ball.radius))
        classes.append(
            ColorClass(
                name=color_name(rgb),
                rgb=rgb,
                hue_deg=hues[rgb],
                hue_tolerance_deg=min(MAX_HUE_TOLERANCE_DEG, 0.5 * gap),
                min_saturation=SATURATION_FRACTION * saturation,
                min_value=MIN_VALUE,
                radius_range=(
                    RADIUS_RANGE_FACTORS[0] * min(radii),
                    RADIUS_RANGE_FACTORS[1] * max(radii),
                ),
            )
        )
    return tuple(classes)


def _hue_distance(a: float, b: float) -> float:
    """Distance of two hues on the circle [deg]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True)
class SphereFit:
    """A least-squares sphere: centre (3,) [m], radius [m], rms residual [m]."""

    center: np.ndarray
    radius: float
    rms: float


def fit_sphere(points: np.ndarray) -> SphereFit | None:
    """Least-squares sphere through surface points.

    The algebraic fit (linear in the centre and r^2 - |c|^2) starts Gauss-Newton on the
    geometric residuals |p - c| - r.

    Args:
        points: (k, 3) surface points [m], k >= 4.

    Returns:
        The sphere, or None when the points do not determine one (fewer than 4, coplanar).
    """
    if len(points) < 4:
        return None
    origin = points.mean(axis=0)
    p = points - origin  # (k, 3), centred for conditioning
    A = np.column_stack([2.0 * p, np.ones(len(p))])  # (k, 4)
    solution, _, rank, _ = np.linalg.lstsq(A, (p * p).sum(axis=1), rcond=None)
    if rank < 4:
        return None
    center = solution[:3]
    radius_sq = solution[3] + center @ center
    if not radius_sq > 0.0:
        return None
    radius = math.sqrt(radius_sq)
    for _ in range(_GAUSS_NEWTON_ITERATIONS):
        offset = p - center  # (k, 3)
        distance = np.linalg.norm(offset, axis=1)  # (k,)
        if not np.all(distance > 0.0):
            return None
        J = np.column_stack([-offset / distance[:, None], -np.ones(len(p))])  # (k, 4)
        try:
            step = np.linalg.solve(J.T @ J, J.T @ (radius - distance))  # normal equations
        except np.linalg.LinAlgError:
            return None
        center = center + step[:3]
        radius += step[3]
        if np.abs(step).max() < 1e-8:
            break
    residual = np.linalg.norm(p - center, axis=1) - radius
    return SphereFit(
        center=center + origin, radius=float(abs(radius)), rms=float(np.sqrt(np.mean(residual**2)))
    )


class BallDetector:
    """Finds the balls of the given colour classes in RGB-D frames.

    Args:
        classes: The colour classes (`color_classes` of the scene's objects).
        min_pixels: Smallest blob that counts [px], >= 4.
        min_fit_pixels: Smallest blob whose centre and radius come from the sphere fit [px];
            smaller blobs use the silhouette fallback.

    Raises:
        ConfigError: On an argument out of range or two classes of one name.
    """

    def __init__(
        self, classes: Sequence[ColorClass], *, min_pixels: int = 12, min_fit_pixels: int = 30
    ) -> None:
        if not (isinstance(min_pixels, int) and min_pixels >= 4):
            raise ConfigError(f"min_pixels must be an integer >= 4, got {min_pixels}")
        if not (isinstance(min_fit_pixels, int) and min_fit_pixels >= 4):
            raise ConfigError(f"min_fit_pixels must be an integer >= 4, got {min_fit_pixels}")
        names = [c.name for c in classes]
        if len(set(names)) != len(names):
            raise ConfigError(f"colour class names must be unique, got {names}")
        self._classes = tuple(classes)
        self._min_pixels = min_pixels
        self._min_fit_pixels = min_fit_pixels

    @classmethod
    def from_objects(cls, objects: Sequence[ObjectSpec], **options: int) -> BallDetector:
        """The detector of a scene's balls; `options` as for the constructor."""
        return cls(color_classes(objects), **options)

    @property
    def classes(self) -> tuple[ColorClass, ...]:
        """The colour classes, in scene order."""
        return self._classes

    def segment(self, frame: Frame) -> dict[str, np.ndarray]:
        """The (h, w) uint8 mask of every class, by class name (for inspection)."""
        hsv = _hsv(frame.rgb)
        return {c.name: c.mask(hsv) for c in self._classes}

    def detect(self, frame: Frame) -> list[Detection]:
        """The balls in a frame.

        Args:
            frame: An RGB-D frame.

        Returns:
            One detection per plausible blob, by class in scene order, then by blob size.
        """
        hsv = _hsv(frame.rgb)
        detections = []
        for color in self._classes:
            count, labels, stats, _ = cv2.connectedComponentsWithStats(
                color.mask(hsv), connectivity=8
            )
            order = sorted(range(1, count), key=lambda i: -stats[i, cv2.CC_STAT_AREA])
            for label in order:
                if stats[label, cv2.CC_STAT_AREA] < self._min_pixels:
                    break
                x, y, w, h = stats[label, :4]
                window = labels[y : y + h, x : x + w] == label
                rows, cols = np.nonzero(window)
                detection = self._ball(frame, color, cols + x, rows + y)
                if detection is not None:
                    detections.append(detection)
        return detections

    def _ball(
        self, frame: Frame, color: ColorClass, u: np.ndarray, v: np.ndarray
    ) -> Detection | None:
        """The ball a blob's pixels (u, v) show, or None when it is not a plausible ball."""
        camera = frame.camera
        depth = frame.depth[v, u].astype(float)
        finite = np.isfinite(depth)
        u, v, depth = u[finite], v[finite], depth[finite]
        if len(u) < self._min_pixels:
            return None
        points = camera.backproject(u, v, depth)  # (k, 3) near-surface points
        low, high = color.radius_range
        method: Method
        if len(u) >= self._min_fit_pixels:
            fit = fit_sphere(points)
            method = "sphere_fit"
            if fit is None or fit.rms > MAX_RMS_FRACTION * fit.radius:
                return None
        else:
            fit = _silhouette(camera, u, v, points)
            method = "silhouette"
        if not low <= fit.radius <= high:
            return None
        distance = float(np.linalg.norm(fit.center - camera.position))
        disc = math.pi * (camera.fx * fit.radius) ** 2 / max(distance**2 - fit.radius**2, 1e-12)
        visible = min(1.0, len(u) / disc)
        quality = 1.0 / (1.0 + (fit.rms / (_RMS_SCALE * fit.radius)) ** 2)
        if method == "silhouette":
            quality *= 0.5
        return Detection(
            color=color.name,
            center=fit.center,
            radius=fit.radius,
            pixels=len(u),
            confidence=visible * quality,
            method=method,
            rms=fit.rms,
            pixel=np.array([u.mean(), v.mean()]),
        )


def _silhouette(
    camera: PinholeCamera, u: np.ndarray, v: np.ndarray, points: np.ndarray
) -> SphereFit:
    """Radius from the blob's area and depth; centre on the ray through its centroid.

    A sphere of radius r at distance D subtends a half angle a with sin(a) = r / D; its front
    point is at d = D - r. With tan(a) from the blob's equivalent radius sqrt(area / pi),
    r = d sin(a) / (1 - sin(a)).
    """
    sin_a = math.sin(math.atan(math.sqrt(len(u) / math.pi) / camera.fx))
    d_near = float(np.linalg.norm(points - camera.position, axis=1).min())
    radius = d_near * sin_a / (1.0 - sin_a)
    ray = camera.rays(u.mean(), v.mean())
    center = camera.position + ray * (d_near + radius)
    residual = np.linalg.norm(points - center, axis=1) - radius
    return SphereFit(center=center, radius=radius, rms=float(np.sqrt(np.mean(residual**2))))


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """(h, w, 3) float32 HSV of a uint8 RGB image: hue [deg] in [0, 360), s and v in 0..1."""
    return cv2.cvtColor(rgb.astype(np.float32) * (1.0 / 255.0), cv2.COLOR_RGB2HSV)
