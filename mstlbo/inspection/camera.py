"""The inspection camera: a pinhole (sensor, focal length, image size), its presets, and what an asked ground
sample distance (or standoff) and front/side overlap ask of it.

Conventions (docs/inspection.md): the image is landscape and level, its width horizontal along the layer the
vehicle flies, its height vertical. The ground sample distance (GSD) is one pixel's size on a surface facing the
camera square on, at the standoff ``d``: ``GSD = d * sensor_width / (focal_length * image_width)`` (QGroundControl's
CameraCalc computes it from the width the same way). One photo's footprint on that surface is
``d * sensor_width / focal_length`` wide and ``d * sensor_height / focal_length`` high.

Spacing: the front overlap is between neighbouring photos along a layer, the side overlap between layers, so
photos along a layer are at most ``width * (1 - front)`` apart and layers at most ``height * (1 - side)`` apart.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..world.errors import ScenarioError


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: sensor width and height (mm), focal length (mm), image width and height (px)."""

    name: str
    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int

    @property
    def half_fov(self) -> tuple[float, float]:
        """Half the horizontal and the vertical angle of view (radians)."""
        return (math.atan(self.sensor_width_mm / (2.0 * self.focal_length_mm)),
                math.atan(self.sensor_height_mm / (2.0 * self.focal_length_mm)))

    def gsd_cm(self, distance_m: float) -> float:
        """The ground sample distance (cm per pixel) on a surface square on at ``distance_m``."""
        return 100.0 * distance_m * self.sensor_width_mm / (self.focal_length_mm * self.image_width_px)

    def distance_for_gsd(self, gsd_cm: float) -> float:
        """The distance (m) at which a surface square on is seen at ``gsd_cm`` cm per pixel."""
        return gsd_cm * self.focal_length_mm * self.image_width_px / (100.0 * self.sensor_width_mm)

    def footprint(self, distance_m: float) -> tuple[float, float]:
        """One photo's width and height (m) on a surface square on at ``distance_m``."""
        return (distance_m * self.sensor_width_mm / self.focal_length_mm,
                distance_m * self.sensor_height_mm / self.focal_length_mm)

    def to_dict(self) -> dict:
        return {"name": self.name, "sensor_width_mm": self.sensor_width_mm, "sensor_height_mm": self.sensor_height_mm,
                "focal_length_mm": self.focal_length_mm, "image_width_px": self.image_width_px,
                "image_height_px": self.image_height_px}


# The presets (docs/inspection.md, "The camera", says where each number comes from).
PRESETS = {
    # The paper's Solo carries a GoPro HERO4 (Black) on its gimbal: a 1/2.3-inch sensor (6.17 x 4.55 mm, the
    # type's usual active area), 12 MP stills of 4000 x 3000 px, and the 2.77 mm focal length its wide lens writes
    # into the photos' EXIF. The lens is a fisheye; as a pinhole it is conservative (docs/inspection.md).
    "gopro-hero4": Camera("gopro-hero4", 6.17, 4.55, 2.77, 4000, 3000),
    # A generic compact with a rectilinear lens: the same sensor type and image size with a 4.5 mm lens (the
    # 1/2.3-inch compacts of Mission Planner's camera list have 4-5 mm).
    "generic": Camera("generic", 6.17, 4.55, 4.5, 4000, 3000),
}
CAMERA_FIELDS = ("sensor_width_mm", "sensor_height_mm", "focal_length_mm", "image_width_px", "image_height_px")


def camera_from(value, source: str, field: str) -> Camera:
    """A camera from a preset's name, "SW,SH,F,IW,IH" (mm, mm, mm, px, px), or an object with CAMERA_FIELDS
    (and an optional name). Raises ScenarioError naming ``source`` and ``field``."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in PRESETS:
            return PRESETS[key]
        parts = [p.strip() for p in key.split(",")]
        if len(parts) != len(CAMERA_FIELDS):
            raise ScenarioError(source, field, f"must be a preset ({', '.join(PRESETS)}) or SW,SH,F,IW,IH "
                                f"(sensor width, height and focal length in mm, image width and height in px), got {value!r}")
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise ScenarioError(source, field, f"SW,SH,F,IW,IH must be numbers, got {value!r}") from None
        value = dict(zip(CAMERA_FIELDS, numbers), name="custom")
    if not isinstance(value, dict):
        raise ScenarioError(source, field, f"must be a preset ({', '.join(PRESETS)}) or an object with "
                            f"{', '.join(CAMERA_FIELDS)}")
    numbers = {}
    for key in CAMERA_FIELDS:
        v = value.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ScenarioError(source, f"{field}.{key}", f"must be a number > 0, got {v!r}")
        if key.endswith("_px") and float(v) != int(v):
            raise ScenarioError(source, f"{field}.{key}", f"must be a whole number of pixels, got {v!r}")
        numbers[key] = int(v) if key.endswith("_px") else float(v)
    name = value.get("name", "custom")
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(source, f"{field}.name", "must be a non-empty string")
    return Camera(name, **numbers)


# The most a photo may pitch up (degrees): the SITL servo gimbal's MNT_ANGMAX_TIL (sitl/gimbal.py). The Solo's own
# gimbal stops at level (ArduPilot's SoloGimbal::update_target holds its target pitch in [-90, 0]): plan it with 0.
GIMBAL_UP_MAX_DEG = 20.0


@dataclass(frozen=True)
class Spacing:
    """What the camera and the asked GSD (or standoff) and overlaps make of a scan over flat faces.

    standoff: the distance from the surface (m); gsd_cm: the GSD there; footprint: one photo's width and height
    on the surface (m); along: the most a layer's photos may be apart (m, on the surface); layer: the most
    two layers may be apart (m); up_deg: the most the gimbal may pitch a photo up (whole degrees)."""
    camera: Camera
    standoff: float
    gsd_cm: float
    front: float  # overlap along a layer, 0..1
    side: float  # overlap between layers, 0..1
    footprint: tuple[float, float]
    along: float
    layer: float
    up_deg: float = GIMBAL_UP_MAX_DEG

    def to_dict(self) -> dict:
        return {"camera": self.camera.to_dict(), "standoff_m": self.standoff, "gsd_cm_px": self.gsd_cm,
                "overlap_front_percent": 100.0 * self.front, "overlap_side_percent": 100.0 * self.side,
                "footprint_m": {"width": self.footprint[0], "height": self.footprint[1]},
                "photo_spacing_m": self.along, "layer_spacing_m": self.layer, "gimbal_up_deg": self.up_deg}


def spacing(camera: Camera, gsd_cm: float | None = None, standoff: float | None = None, front: float = 0.7,
            side: float = 0.6, source: str = "<inspect>", up_deg: float = GIMBAL_UP_MAX_DEG) -> Spacing:
    """The scan's spacing from the GSD (cm/px) or the standoff (m), exactly one given, the overlaps (0..1,
    below 1) and the most the gimbal pitches up (whole degrees, 0..GIMBAL_UP_MAX_DEG). Raises ScenarioError
    naming the field."""
    if (gsd_cm is None) == (standoff is None):
        raise ScenarioError(source, "inspect.gsd_cm", "give the ground sample distance or the standoff, one of the two")
    for key, v in (("gsd_cm", gsd_cm), ("standoff_m", standoff)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ScenarioError(source, f"inspect.{key}", f"must be > 0, got {v}")
    for key, v in (("front", front), ("side", side)):
        if not (math.isfinite(v) and 0.0 <= v < 1.0):
            raise ScenarioError(source, f"inspect.overlap.{key}", f"must be a percentage in [0, 100), got {100 * v:g}")
    if not (math.isfinite(up_deg) and 0.0 <= up_deg <= GIMBAL_UP_MAX_DEG and float(up_deg).is_integer()):
        raise ScenarioError(source, "inspect.gimbal_up_deg",
                            f"must be a whole number of degrees in [0, {GIMBAL_UP_MAX_DEG:g}], got {up_deg:g}")
    d = camera.distance_for_gsd(gsd_cm) if standoff is None else float(standoff)
    w, h = camera.footprint(d)
    return Spacing(camera, d, camera.gsd_cm(d), front, side, (w, h), w * (1.0 - front), h * (1.0 - side), float(up_deg))


def even_centres(length: float, footprint: float, step: float) -> list[float]:
    """Photo centres along a run of ``length`` (m) covering it end to end with footprints of ``footprint`` (m)
    at most ``step`` (m) apart: the fewest such photos, spread evenly from footprint/2 to length - footprint/2
    (one in the middle where one footprint covers the run)."""
    if length <= footprint:
        return [0.5 * length]
    n = max(2, math.ceil((length - footprint) / step - 1e-9) + 1)  # a run a hair longer than one footprint: two
    return [0.5 * footprint + k * (length - footprint) / (n - 1) for k in range(n)]
