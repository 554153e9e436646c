"""The simulator: airframe aerodynamics, turbulence, MuJoCo glue, scene and rendering."""
