"""What the onboard camera sees: per-episode looks of the scene and the camera, and held-out looks.

A `Look` fixes everything visual of an episode: the sun (time of day), the sky fill light, fog,
the sky, the grass, the runway surface and the camera (exposure gain, contrast, gamma, sensor
noise, motion blur, mounting error). `Look()` is the scene as `assets/runway.xml` draws it.
`TRAINING` is a `LookRanges` of per-episode draws; `HELD_OUT` are named looks outside it (each
leaves TRAINING in at least one field, listed by `LookRanges.outside`); `SWEEP` names the
photometric sweep. Why each range is what it is: docs/looks.md.

    env = mjland.load("land_random", look="random")   # a TRAINING draw every episode
    env = mjland.load("land_random", look="dusk")     # a held-out look
    env = mjland.load("land_random", look="gain=0.7,noise_sigma=8")

The scene is edited in `physics.model` at each reset (lights, material colours and texture ids,
the camera's mounting quaternion, the sky texture re-uploaded only when it changes); textures a
look can choose are compiled in once by `scene_physics`. MuJoCo bakes fog into the GL context
when it is made, so each fog level has its own renderer, all made at the first frame.
"""

import dataclasses
import math
import typing

import mujoco
import numpy as np
from dm_control.mujoco import wrapper

from mjland.sim import runway
from mjland.sim.physics import LandingPhysics, asset_path
from mjland.sim.rendering import IMAGE_SIZE, OnboardCamera

# Fog: (start, end) in m of linear fog in the scene's haze colour; None is clear air. The runway is
# seen from 15-60 m on the approach: "thin" barely veils it, "heavy" (held out) greys it out.
FOGS = {"none": None, "thin": (60.0, 400.0), "light": (30.0, 200.0), "heavy": (8.0, 70.0)}
# Ground textures: "checker" is the scene's own; the others are compiled in by `scene_physics`.
GRASSES = {
    "checker": None,
    "mottled": dict(builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, rgb1=(0.39, 0.575, 0.26), rgb2=(0.39, 0.575, 0.26),
                    mark=mujoco.mjtMark.mjMARK_RANDOM, markrgb=(0.3, 0.47, 0.2), random=0.3),
    "patchy": dict(builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=(0.33, 0.52, 0.22), rgb2=(0.45, 0.63, 0.3),
                   mark=mujoco.mjtMark.mjMARK_RANDOM, markrgb=(0.28, 0.44, 0.18), random=0.12),
}
# Runway surfaces: `runway.texture` options; "asphalt" is the scene's own (`assets/runway.png`).
RUNWAYS = {
    "asphalt": None,
    "dark_asphalt": dict(surface=50),
    "light_asphalt": dict(surface=90),
    "asphalt_worn": dict(wear=0.3),
    "dark_asphalt_worn": dict(surface=50, wear=0.3),
    "light_asphalt_worn": dict(surface=90, wear=0.3),
    "concrete": dict(surface=150, noise=4),     # held out: pavement brighter than any training draw
    "worn_paint": dict(wear=0.9),               # held out: markings mostly gone
}

# The scene's sun in runway.xml: dir (-0.35, 0.25, -1), diffuse (0.65, 0.65, 0.62).
SUN_ELEVATION_DEG = math.degrees(math.atan2(1.0, math.hypot(0.35, 0.25)))
SUN_AZIMUTH_DEG = math.degrees(math.atan2(-0.25, 0.35))     # towards the sun, from +x, left positive
SUN_BLUE = 0.62 / 0.65
GRASS_SQUARE_M = 8.0        # the scene's checker: texrepeat 125 over the 2 km ground, 2 squares a tile
MID_GREY = 127.5            # contrast pivots about it
NOISE_FRAMES = 2            # sensor noise: frames drawn per episode, each shown with a random shift
NOISE_SHIFT = 16            # pixels of that shift in each direction
_LUMA = np.array([0.299, 0.587, 0.114])

# Valid values of each scalar field (a ValueError names the field otherwise).
_BOUNDS = dict(sun_elevation_deg=(0.0, 90.0), sun_azimuth_deg=(-180.0, 180.0), sun_intensity=(0.0, 2.0),
               sun_warmth=(0.0, 1.0), ambient=(0.0, 1.0), headlight=(0.0, 1.0), sky_brightness=(0.0, 1.5),
               sky_saturation=(0.0, 1.0), grass_square_m=(0.5, 100.0), grass_tone=(0.05, 1.0),
               grass_dryness=(0.0, 1.0), runway_tone=(0.05, 1.0), gain=(0.05, 4.0), contrast=(0.0, 2.0),
               gamma=(0.2, 5.0), noise_sigma=(0.0, 64.0), mount_roll_deg=(-10.0, 10.0),
               mount_pitch_deg=(-10.0, 10.0), mount_yaw_deg=(-10.0, 10.0))
_CHOICES = dict(fog=FOGS, grass_pattern=GRASSES, runway_surface=RUNWAYS, blur_px=(0, 1, 2, 3))


@dataclasses.dataclass(frozen=True)
class Look:
    """Everything visual of an episode; the defaults are the scene of `assets/runway.xml`.

    Sun: elevation and azimuth (towards the sun, from the runway's +x, left positive) in deg,
    diffuse intensity, warmth (0: the scene's near-white, 1: a sunset orange). Sky fill light:
    `ambient` and `headlight` (MuJoCo's headlight ambient and diffuse, grey). `fog`: a FOGS name.
    Sky: brightness and saturation of the sky texture. Grass: a GRASSES pattern, its square size
    in m, tone (material colour scale) and dryness (0 green, 1 straw). Runway: a RUNWAYS surface
    and tone. Camera: exposure `gain`, `contrast` about mid-grey, `gamma` (out = in^gamma),
    Gaussian sensor noise sigma in grey levels at the sensor (before the tone curve: at gain,
    contrast and gamma 1 it is the image's), vertical motion blur in pixels, and the camera's
    mounting error about its own x (pitch), y (yaw) and z (roll) axes in deg.
    """
    sun_elevation_deg: float = SUN_ELEVATION_DEG
    sun_azimuth_deg: float = SUN_AZIMUTH_DEG
    sun_intensity: float = 0.65
    sun_warmth: float = 0.0
    ambient: float = 0.35
    headlight: float = 0.55
    fog: str = "none"
    sky_brightness: float = 1.0
    sky_saturation: float = 1.0
    grass_pattern: str = "checker"
    grass_square_m: float = GRASS_SQUARE_M
    grass_tone: float = 1.0
    grass_dryness: float = 0.0
    runway_surface: str = "asphalt"
    runway_tone: float = 1.0
    gain: float = 1.0
    contrast: float = 1.0
    gamma: float = 1.0
    noise_sigma: float = 0.0
    blur_px: int = 0
    mount_roll_deg: float = 0.0
    mount_pitch_deg: float = 0.0
    mount_yaw_deg: float = 0.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check(field.name, getattr(self, field.name))


def _check(name, value):
    """Raises ValueError unless `value` is valid for Look field `name`."""
    if name in _CHOICES:
        if value not in _CHOICES[name] or isinstance(value, bool):
            raise ValueError(f"look {name} must be one of {list(_CHOICES[name])}, got {value!r}")
        return
    lo, hi = _BOUNDS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise ValueError(f"look {name} must be a number in [{lo}, {hi}], got {value!r}")


@dataclasses.dataclass(frozen=True)
class LookRanges:
    """Per-episode draws of a `Look`: each scalar field uniform in (lo, hi), each choice uniform over
    its tuple (a choice listed twice is drawn twice as often)."""
    sun_elevation_deg: tuple
    sun_azimuth_deg: tuple
    sun_intensity: tuple
    sun_warmth: tuple
    ambient: tuple
    headlight: tuple
    fog: tuple
    sky_brightness: tuple
    sky_saturation: tuple
    grass_pattern: tuple
    grass_square_m: tuple
    grass_tone: tuple
    grass_dryness: tuple
    runway_surface: tuple
    runway_tone: tuple
    gain: tuple
    contrast: tuple
    gamma: tuple
    noise_sigma: tuple
    blur_px: tuple
    mount_roll_deg: tuple
    mount_pitch_deg: tuple
    mount_yaw_deg: tuple

    def __post_init__(self):
        for name, values in self._items():
            if name in _CHOICES:
                if not isinstance(values, tuple) or not values:
                    raise ValueError(f"look range {name} must be a non-empty tuple of choices, got {values!r}")
            elif not (isinstance(values, tuple) and len(values) == 2 and values[0] <= values[1]):
                raise ValueError(f"look range {name} must be a (lo, hi) tuple with lo <= hi, got {values!r}")
            for value in values:
                _check(name, value)

    def _items(self):
        return ((field.name, getattr(self, field.name)) for field in dataclasses.fields(self))

    def sample(self, rng: np.random.Generator) -> Look:
        """One draw, in field order, from `rng`."""
        values = {}
        for name, choices in self._items():
            if name in _CHOICES:
                values[name] = choices[int(rng.integers(len(choices)))]
            else:
                values[name] = float(rng.uniform(*choices))
        return Look(**values)

    def outside(self, look: Look) -> list:
        """The fields of `look` that no draw reaches (empty: `look` is a possible draw)."""
        names = []
        for name, values in self._items():
            value = getattr(look, name)
            if not (value in values if name in _CHOICES else values[0] <= value <= values[1]):
                names.append(name)
        return names


TRAINING = LookRanges(
    sun_elevation_deg=(20.0, 80.0), sun_azimuth_deg=(-180.0, 180.0), sun_intensity=(0.35, 0.8),
    sun_warmth=(0.0, 0.4), ambient=(0.15, 0.4), headlight=(0.3, 0.6),
    fog=("none", "none", "thin", "light"),     # half the episodes in clear air (a fogged frame costs ~3% more)
    sky_brightness=(0.7, 1.1), sky_saturation=(0.3, 1.0), grass_pattern=tuple(GRASSES),
    grass_square_m=(4.0, 12.0), grass_tone=(0.75, 1.0), grass_dryness=(0.0, 0.5),
    runway_surface=("asphalt", "dark_asphalt", "light_asphalt", "asphalt_worn", "dark_asphalt_worn",
                    "light_asphalt_worn"),
    runway_tone=(0.85, 1.0), gain=(0.8, 1.25), contrast=(0.8, 1.2), gamma=(0.85, 1.2), noise_sigma=(0.0, 3.0),
    blur_px=(0, 1), mount_roll_deg=(-1.5, 1.5), mount_pitch_deg=(-1.5, 1.5), mount_yaw_deg=(-1.5, 1.5))

DEFAULT = Look()
HELD_OUT = {
    # Sun 5 deg up and orange, below every training draw's; weak fill light; a dim sky.
    "dusk": dataclasses.replace(DEFAULT, sun_elevation_deg=5.0, sun_intensity=0.5, sun_warmth=1.0, ambient=0.2,
                                headlight=0.35, sky_brightness=0.5),
    # No direct sun, a bright grey sky fill, heavy fog, a colourless sky.
    "overcast": dataclasses.replace(DEFAULT, sun_intensity=0.1, ambient=0.5, headlight=0.35, fog="heavy",
                                    sky_saturation=0.0, sky_brightness=0.8),
    # Sun overhead at full strength and an over-exposed camera.
    "noon_glare": dataclasses.replace(DEFAULT, sun_elevation_deg=88.0, sun_intensity=1.0, gain=1.6),
    "concrete": dataclasses.replace(DEFAULT, runway_surface="concrete"),
    "worn_paint": dataclasses.replace(DEFAULT, runway_surface="worn_paint"),
    # Under-exposed and noisy, as a small camera in poor light: sigma 20 at the sensor, ~9 in the image.
    "low_light_noisy": dataclasses.replace(DEFAULT, gain=0.45, noise_sigma=20.0),
}
SWEEP = ("gain=0.5", "gain=0.7", "gain=1.3", "gain=1.5", "contrast=0.5", "contrast=0.75", "noise_sigma=4",
         "noise_sigma=8", "noise_sigma=12", "gamma=0.7", "gamma=1.4")


def named(name: str) -> Look:
    """'default', a HELD_OUT name, or 'field=value[,field=value...]' changes of the default look.

    Raises:
      ValueError: an unknown name or field, or a value the field does not take.
    """
    if name == "default":
        return DEFAULT
    if name in HELD_OUT:
        return HELD_OUT[name]
    if "=" not in name:
        raise ValueError(f"Unknown look {name!r}; valid: random, default, {', '.join(HELD_OUT)} "
                         "or field=value changes of the default (e.g. gain=0.7,noise_sigma=8)")
    fields = [field.name for field in dataclasses.fields(Look)]
    changes = {}
    for item in name.split(","):
        key, _, text = item.partition("=")
        if key not in fields:
            raise ValueError(f"Unknown look field {key!r} in {name!r}; valid: {', '.join(fields)}")
        if key in _CHOICES and key != "blur_px":     # names; blur_px is a choice of integers
            changes[key] = text
            continue
        try:
            changes[key] = int(text) if key == "blur_px" else float(text)
        except ValueError:
            raise ValueError(f"look {key} must be a number, got {text!r} in {name!r}") from None
    return dataclasses.replace(DEFAULT, **changes)


def resolve(spec) -> typing.Union[Look, LookRanges, None]:
    """The look source of `mjland.load(..., look=spec)`: None (the scene as it is, no looks),
    'random' (TRAINING draws), a name for `named`, a `Look` or a `LookRanges`."""
    if spec is None or isinstance(spec, (Look, LookRanges)):
        return spec
    if spec == "random":
        return TRAINING
    if isinstance(spec, str):
        return named(spec)
    raise ValueError(f"look must be None, 'random', a look name, a Look or a LookRanges, got {spec!r}")


def scene_physics() -> LandingPhysics:
    """The runway scene with every GRASSES and RUNWAYS texture compiled in (a look picks among them)."""
    spec = mujoco.MjSpec.from_file(str(asset_path("runway.xml")))
    spec.visual.rgba.fog = spec.visual.rgba.haze      # fog in the horizon's haze colour
    for name, options in GRASSES.items():
        if options is not None:
            spec.add_texture(name=f"grass_{name}", type=mujoco.mjtTexture.mjTEXTURE_2D, width=64, height=64,
                             **options)
    for name, options in RUNWAYS.items():
        if options is not None:
            add_image_texture(spec, f"runway_{name}", runway.texture(**options))
    return LandingPhysics.from_model(wrapper.MjModel(spec.compile()))


def add_image_texture(spec: mujoco.MjSpec, name: str, image: np.ndarray) -> None:
    """Adds a 2D texture of a uint8 RGB image (rows top to bottom, as a PNG file's) to `spec`."""
    height, width, _ = image.shape
    texture = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=width, height=height,
                               nchannel=3)
    texture.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()


def _texture_ids(model, kind: str, variants: dict) -> dict:
    """{variant: texture id}: the scene's own texture `kind` for None options, else `kind_variant`."""
    return {name: model.texture(kind if options is None else f"{kind}_{name}").id
            for name, options in variants.items()}


class SceneLooks:
    """Shows a `Look` in a `scene_physics()` model: sun, fill light, sky, materials, camera mount."""

    def __init__(self, physics):
        model = self._model = physics.model.ptr
        try:
            self._grass_textures = _texture_ids(model, "grass", GRASSES)
            self._runway_textures = _texture_ids(model, "runway", RUNWAYS)
        except KeyError as error:
            raise ValueError("looks need the scene of mjland.sim.looks.scene_physics() (its textures), "
                             f"missing {error}") from None
        self._sun = model.light("sun").id
        self._grass, self._runway = model.material("grass").id, model.material("runway").id
        self._ground_size = 2.0 * model.geom("ground").size[0]
        self._camera = model.camera("onboard").id
        self._mount = model.cam_quat[self._camera].copy()
        self.sky_texture = model.texture("sky").id
        start = model.tex_adr[self.sky_texture]
        size = model.tex_width[self.sky_texture] * model.tex_height[self.sky_texture] * 3
        self._sky_data = model.tex_data[start:start + size]
        texels = self._sky_data.reshape(-1, 3).astype(np.float32)
        self._sky_grey = texels @ _LUMA.astype(np.float32)[:, None]      # (texels, 1)
        self._sky_colour = texels - self._sky_grey                        # what saturation scales
        self._sky_shown = (1.0, 1.0)
        self.sky_version = 0      # counts sky texture changes: cameras re-upload it when it moves on

    def apply(self, look: Look) -> None:
        """Writes `look` into the model (before the episode's `forward`, which moves the lights and camera)."""
        model = self._model
        elevation, azimuth = math.radians(look.sun_elevation_deg), math.radians(look.sun_azimuth_deg)
        model.light_dir[self._sun] = (-math.cos(elevation) * math.cos(azimuth),
                                      -math.cos(elevation) * math.sin(azimuth), -math.sin(elevation))
        warmth = look.sun_warmth
        model.light_diffuse[self._sun] = look.sun_intensity * np.array([1.0, 1.0 - 0.3 * warmth,
                                                                        SUN_BLUE - 0.6 * warmth])
        model.vis.headlight.ambient[:] = look.ambient
        model.vis.headlight.diffuse[:] = look.headlight
        role = mujoco.mjtTextureRole.mjTEXROLE_RGB
        model.mat_texid[self._grass, role] = self._grass_textures[look.grass_pattern]
        # Dry grass: green and most of the blue fade, red stays.
        model.mat_rgba[self._grass, :3] = look.grass_tone * np.array(
            [1.0, 1.0 - 0.2 * look.grass_dryness, 1.0 - 0.6 * look.grass_dryness])
        model.mat_texrepeat[self._grass] = self._ground_size / (2.0 * look.grass_square_m)
        model.mat_texid[self._runway, role] = self._runway_textures[look.runway_surface]
        model.mat_rgba[self._runway, :3] = look.runway_tone
        model.cam_quat[self._camera] = mount_quaternion(self._mount, look)
        self._show_sky(look.sky_brightness, look.sky_saturation)

    def _show_sky(self, brightness, saturation):
        if (brightness, saturation) == self._sky_shown:
            return
        sky = brightness * self._sky_grey + (brightness * saturation) * self._sky_colour
        np.clip(np.rint(sky, out=sky), 0, 255, out=sky)
        self._sky_data[:] = sky.ravel()
        self._sky_shown = (brightness, saturation)
        self.sky_version += 1


def mount_quaternion(mount: np.ndarray, look: Look) -> np.ndarray:
    """The camera's quaternion in its body turned by the look's mounting error (camera x, y, z axes)."""
    quaternion = np.array(mount, dtype=float)
    for axis, degrees in (((1.0, 0.0, 0.0), look.mount_pitch_deg), ((0.0, 1.0, 0.0), look.mount_yaw_deg),
                          ((0.0, 0.0, 1.0), look.mount_roll_deg)):
        turn = np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, np.array(axis), math.radians(degrees))
        mujoco.mju_mulQuat(quaternion, quaternion.copy(), turn)
    return quaternion


# -- the camera's response: motion blur, sensor noise, tone curve ----------------------------

def tone_curve(gain, contrast, gamma) -> np.ndarray:
    """The camera's response as a lookup table (256,) uint8 on grey levels, rounded half to even.

    Exposure gain (saturating at 255), then contrast about mid-grey (c v + (1 - c) 127.5), then
    gamma (255 (v/255)^gamma: above 1 darkens the mid-tones). Gain 1, contrast 1, gamma 1 is the
    identity, exactly. Arrays of parameters of shape (B, 1) give B tables, (B, 256).
    """
    gamma = np.asarray(gamma, float)
    level = np.minimum(np.asarray(gain, float) * np.arange(256.0), 255.0)
    level = np.clip(contrast * level + (1.0 - np.asarray(contrast, float)) * MID_GREY, 0.0, 255.0)
    if np.any(gamma != 1.0):
        level = np.where(gamma == 1.0, level, 255.0 * (level / 255.0) ** gamma)
    return np.rint(level).astype(np.uint8)


def blur_sum(grey: np.ndarray, pixels: int) -> np.ndarray:
    """Each pixel plus the `pixels` rows above it (the top row repeated), uint16.

    The ground flows down the onboard image as the aircraft flies on: the blur runs along columns.
    """
    total = grey.astype(np.uint16)
    for k in range(1, pixels + 1):
        total[k:] += grey[:-k]
        total[:k] += grey[0]
    return total


def _rounded_mean(total, taps: int):
    """total / taps rounded half up, on integers."""
    return (total + taps // 2) // taps


def motion_blur(grey: np.ndarray, pixels: int) -> np.ndarray:
    """The mean of each pixel and the `pixels` rows above it, rounded half up, uint8."""
    return _rounded_mean(blur_sum(grey, pixels), pixels + 1).astype(np.uint8)


def noise_bank(sigma: float, rng: np.random.Generator, size: int = IMAGE_SIZE) -> np.ndarray:
    """NOISE_FRAMES frames of Gaussian noise, sigma in grey levels, float32, NOISE_SHIFT pixels larger."""
    shape = (NOISE_FRAMES, size + NOISE_SHIFT, size + NOISE_SHIFT)
    return sigma * rng.standard_normal(shape, dtype=np.float32)


class CameraResponse:
    """One episode's camera: motion blur, then sensor noise (both before the sensor clips at 0-255),
    then the tone curve; off entirely for the default camera.

    The three run as one table lookup indexed by the blur's sum of taps plus noise in the same units.
    Drawing 16k normals a frame would cost ~10% of an env step: NOISE_FRAMES frames are drawn per
    episode and each frame takes one at a random shift of up to NOISE_SHIFT pixels.
    """

    OFFSET_BLOCK = 256     # frames of noise shifts drawn at a time

    def __init__(self, look: Look, rng: np.random.Generator):
        self._pixels = look.blur_px
        taps = self._pixels + 1
        camera_is_ideal = (taps == 1 and look.noise_sigma == 0 and look.gain == 1.0 and look.contrast == 1.0
                           and look.gamma == 1.0)
        self._rng = rng
        self._table = self._noise = None
        if camera_is_ideal:
            return
        # Index: sum of taps + margin + noise (in taps x grey levels); beyond the margin it saturates.
        self._margin = 255 * taps
        full_scale = np.clip(np.arange(3 * self._margin + 1) - self._margin, 0, self._margin)
        self._table = tone_curve(look.gain, look.contrast, look.gamma)[_rounded_mean(full_scale, taps)]
        if look.noise_sigma > 0:
            noise = np.rint(noise_bank(taps * look.noise_sigma, rng))
            self._noise = (np.clip(noise, -self._margin, self._margin) + self._margin).astype(np.uint16)
            self._shifts, self._next = None, self.OFFSET_BLOCK

    def __call__(self, grey: np.ndarray) -> np.ndarray:
        """The observed image of a rendered grey (H, W) uint8 frame."""
        if self._table is None:
            return grey
        signal = blur_sum(grey, self._pixels) if self._pixels else grey
        if self._noise is not None:
            return np.take(self._table, self._noise_frame(*grey.shape) + signal)
        return np.take(self._table[self._margin:], signal)

    def _noise_frame(self, rows, columns):
        if self._next == self.OFFSET_BLOCK:
            self._shifts = self._rng.integers(0, (NOISE_FRAMES, NOISE_SHIFT + 1, NOISE_SHIFT + 1),
                                              size=(self.OFFSET_BLOCK, 3)).tolist()   # Python ints slice faster
            self._next = 0
        frame, row, column = self._shifts[self._next]
        self._next += 1
        return self._noise[frame, row:row + rows, column:column + columns]


class Looks:
    """The looks of one landing environment: each episode's `Look`, shown in the scene and the camera.

    The task calls `start_episode` at each reset and `render` for each observation.
    """

    def __init__(self, source: typing.Union[Look, LookRanges], pipeline: str = "direct"):
        """Args:
          source: a `Look` (every episode) or a `LookRanges` (one draw an episode).
          pipeline: the image pipeline of `mjland.sim.rendering.PIPELINES`.
        """
        self.source = source
        self._pipeline = pipeline
        # Each fog once: a choice may be listed twice to be drawn twice as often.
        self._fogs = tuple(dict.fromkeys(source.fog)) if isinstance(source, LookRanges) else (source.fog,)
        self._physics = self._scene = self._response = None
        self._cameras, self._sky_uploaded = {}, {}
        self.look = None

    def start_episode(self, physics, rng: np.random.Generator) -> Look:
        """Draws (or takes) the episode's look from `rng`, writes it into the model; returns it."""
        if self._scene is None:
            self._physics, self._scene = physics, SceneLooks(physics)
        self.look = self.source.sample(rng) if isinstance(self.source, LookRanges) else self.source
        self._scene.apply(self.look)
        self._response = CameraResponse(self.look, rng)
        return self.look

    def render(self) -> np.ndarray:
        """The episode's observation, (128, 128, 1) uint8."""
        if not self._cameras:
            # All at once, each with a first frame: a context costs ~0.25 s and its first frame ~50 ms of
            # llvmpipe compiling its shaders (later looks compile nothing), neither to be paid mid-training.
            for fog in self._fogs:
                camera = self._cameras[fog] = OnboardCamera(self._physics, self._pipeline, FOGS[fog])
                camera.render()
                self._sky_uploaded[fog] = self._scene.sky_version
        camera = self._cameras[self.look.fog]
        if self._sky_uploaded[self.look.fog] != self._scene.sky_version:
            camera.upload_texture(self._scene.sky_texture)
            self._sky_uploaded[self.look.fog] = self._scene.sky_version
        return self._response(camera.render()[:, :, 0])[:, :, None]

    def close(self):
        for camera in self._cameras.values():
            camera.close()
