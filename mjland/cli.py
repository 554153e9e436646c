"""What the command-line entry points share: the weather flags and errors without tracebacks.

Every `python -m mjland.<tool>` and `train.py` runs its `main` through `run`: the project's own input
errors (a `ValueError`, a missing, unreadable or unwritable file, or a full disk, each raised with a message that
names the problem) end the command with that message on one line and exit status 2. Anything else is a
bug and keeps its traceback; `MJLAND_TRACEBACK=1` shows the traceback of input errors too.
"""

import dataclasses
import os
import sys

from absl import app, flags

from mjland.files import DiskFullError
from mjland.sim import turbulence
from mjland.weather import CALM, Weather, parse_turbulence

INPUT_ERRORS = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError,
                DiskFullError)
INPUT_ERROR_STATUS = 2


def define_weather_flags(fraction: bool = False, flag_values=flags.FLAGS) -> None:
    """Defines --wind, --turbulence, --turbulence_axes, --wind_draw, --w20_draw (and with `fraction`,
    --turbulence_fraction)."""
    define = dict(flag_values=flag_values)
    flags.DEFINE_string("wind", None, "Steady wind x,y,z in m/s (world frame, the velocity of the air): "
                        "0,2,0 is a 2 m/s crosswind from the right.", **define)
    flags.DEFINE_string("turbulence", None, "Dryden turbulence: light, moderate, severe or W20 in m/s.", **define)
    flags.DEFINE_string("turbulence_axes", turbulence.AXES, "Gust components of --turbulence to keep: a subset "
                        "of uvw (along the flight direction, lateral, vertical).", **define)
    flags.DEFINE_float("wind_draw", 0.0, "Each episode adds a steady wind of up to this speed (m/s) from a "
                       "direction drawn per episode.", lower_bound=0.0, **define)
    flags.DEFINE_list("w20_draw", None, "low,high: each turbulent episode's W20 (m/s) drawn in this range, "
                      "instead of --turbulence.", **define)
    if fraction:
        flags.DEFINE_float("turbulence_fraction", 1.0, "Share of the episodes flown in the turbulence, drawn per "
                           "episode; the others are calm.", **define)


# Each `Weather` field and the flag that sets it.
WEATHER_FLAGS = dict(wind="wind", turbulence="turbulence", axes="turbulence_axes", fraction="turbulence_fraction",
                     wind_draw="wind_draw", w20_draw="w20_draw")


def weather_from_flags(values=flags.FLAGS, base: Weather = CALM) -> Weather:
    """The `Weather` of the flags `define_weather_flags` defined: a field whose flag is left at its
    default keeps `base`'s (calm air, or the weather a resumed run recorded).

    Args:
      values: the parsed flags.
      base: the weather the given flags change.
    """
    given = {field: values[name].value for field, name in WEATHER_FLAGS.items()
             if name in values and not values[name].using_default_value}
    if "wind" in given:
        given["wind"] = Weather.from_text(wind=given["wind"]).wind
    if "w20_draw" in given:
        given["w20_draw"] = Weather.from_text(w20_draw=given["w20_draw"]).w20_draw
    if "turbulence" in given:
        given["turbulence"] = parse_turbulence(given["turbulence"])
    return dataclasses.replace(base, **given)


def guarded(main):
    """`main` with the project's input errors turned into one line on stderr and exit status 2."""
    def wrapped(argv):
        try:
            return main(argv)
        except INPUT_ERRORS as error:
            if os.environ.get("MJLAND_TRACEBACK"):
                raise
            sys.stderr.write(f"error: {error}\n")
            sys.stderr.flush()
            sys.exit(INPUT_ERROR_STATUS)
    return wrapped


def run(main) -> None:
    """`absl.app.run(main)` with input errors reported as one line (see the module docstring)."""
    app.run(guarded(main))
