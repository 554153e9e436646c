<!-- mjland scene: a paved small-UAV strip in a grass field, with the Techpod.

World frame: z up; the runway centreline starts at the origin and runs along +x
(paper, Figure 7). Paved area: x in [0, 120] m, y in [-5, 5] m (dimensions and
markings: mjland/sim/runway.py, which also generates runway.png).
-->
<mujoco model="mjland_runway">
  <include file="techpod.xml"/>

  <!-- Pin the extent: znear/zfar scale with it (znear 0.1 m, zfar 400 m). -->
  <statistic extent="5" center="0 0 1"/>

  <visual>
    <!-- Shadows and MSAA off: they cost 10-20x at 128x128 on a CPU renderer.
         mjland.sim.rendering turns shadows on for videos. -->
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.02" zfar="80" haze="0.2"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.55 0.55 0.55" specular="0 0 0"/>
    <global offwidth="640" offheight="480" elevation="-20" azimuth="160"/>
    <rgba haze="0.75 0.82 0.9 1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.94 1" width="64" height="64"/>
    <!-- Mown-field checker, 8 m squares, low luminance contrast: motion cues for the camera. -->
    <texture name="grass" type="2d" builtin="checker" rgb1="0.36 0.55 0.24" rgb2="0.42 0.6 0.28"
             mark="random" markrgb="0.3 0.47 0.2" random="0.05" width="64" height="64"/>
    <material name="grass" texture="grass" texrepeat="125 125" reflectance="0"/>
    <texture name="runway" type="2d" file="runway.png"/>
    <material name="runway" texture="runway" texrepeat="1 1" reflectance="0" specular="0"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 50" dir="-0.35 0.25 -1" diffuse="0.65 0.65 0.62"
           specular="0.1 0.1 0.1" castshadow="true"/>
    <!-- The third size of a plane is its grid spacing when drawn: keep it coarse (cheap to render). -->
    <geom name="ground" type="plane" size="1000 1000 100" material="grass" friction="0.45 0.005 0.0001"
          contype="1" conaffinity="1"/>
    <!-- Paint and asphalt are visual: contact is with the ground plane below (1 cm). -->
    <geom name="runway" type="plane" pos="60 0 0.01" size="60 5 10" material="runway" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
