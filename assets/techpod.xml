<!-- Techpod fixed-wing UAV (ETH-ASL), for mjland.

Frames: body frame FLU (x forward, y left, z up), origin at the centre of mass.
Mass and inertia: the 2016 flight identification (Stastny; RotorS techpod.yaml),
see assets/README.md. Aerodynamic forces are not modelled here: mjland.sim.aero
computes them every physics step from the air-relative velocity and the actual
joint angles of the five hinged surfaces below.

Surface sign convention (all five): positive = trailing edge DOWN for the
ailerons, elevator and flaps, trailing edge to the RIGHT (starboard) for the
rudder. The right aileron is NOT mirrored: a roll to the right (right wing down)
needs left_aileron > 0 and right_aileron < 0.
-->
<mujoco model="techpod">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.004" integrator="implicitfast" density="0" viscosity="0" gravity="0 0 -9.81"/>

  <default>
    <default class="techpod">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" material="airframe"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" friction="0.45 0.005 0.0001"
              solref="0.01 1" rgba="0.8 0.2 0.2 0.4"/>
      </default>
      <default class="surface">
        <!-- Servo: position loop with joint damping, tau = damping / kp = 0.05 s. -->
        <joint type="hinge" axis="0 -1 0" range="-0.35 0.35" damping="0.02" armature="1e-4"/>
        <position kp="0.4" ctrlrange="-0.35 0.35"/>
        <geom type="box" group="2" contype="0" conaffinity="0" density="0" material="surface"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="airframe" rgba="0.92 0.92 0.9 1" specular="0.3" shininess="0.4"/>
    <material name="surface" rgba="0.85 0.3 0.15 1" specular="0.2"/>
    <material name="dark" rgba="0.12 0.12 0.12 1"/>
  </asset>

  <worldbody>
    <body name="techpod" pos="0 0 12" childclass="techpod">
      <freejoint name="techpod"/>
      <!-- 2.65 kg flight-identified mass less the five 2 g control surfaces. -->
      <inertial pos="0 0 0" mass="2.64" fullinertia="0.16632 0.3899 0.5243 0 0.0755 0"/>

      <!-- Visual airframe: pod fuselage, high wing, boom, T-tail, pusher prop. -->
      <geom name="pod" class="visual" type="ellipsoid" pos="0.05 0 -0.03" size="0.38 0.08 0.085"/>
      <geom name="canopy" class="visual" type="ellipsoid" pos="0.2 0 0.02" size="0.14 0.05 0.05" material="dark"/>
      <geom name="wing" class="visual" type="box" pos="0.03 0 0.06" size="0.07 1.295 0.01"/>
      <geom name="boom" class="visual" type="capsule" fromto="-0.02 0 0.085 -0.72 0 0.085" size="0.016"/>
      <geom name="fin" class="visual" type="box" pos="-0.69 0 0.19" size="0.055 0.005 0.11"/>
      <geom name="stabiliser" class="visual" type="box" pos="-0.69 0 0.305" size="0.05 0.26 0.005"/>
      <geom name="spinner" class="visual" type="ellipsoid" pos="-0.345 0 -0.03" size="0.03 0.02 0.02" material="dark"/>
      <geom name="prop_blade_1" class="visual" type="box" pos="-0.35 0 0.02" size="0.004 0.012 0.05" euler="0.3 0 0" material="dark"/>
      <geom name="prop_blade_2" class="visual" type="box" pos="-0.35 0 -0.08" size="0.004 0.012 0.05" euler="0.3 0 0" material="dark"/>

      <!-- Collision: belly skid line of the pod (no landing gear), wing, boom, tail. -->
      <geom name="belly" class="collision" type="capsule" fromto="0.3 0 -0.075 -0.25 0 -0.075" size="0.04"/>
      <geom name="wing_collision" class="collision" type="box" pos="0.03 0 0.06" size="0.09 1.295 0.01"/>
      <geom name="tail_collision" class="collision" type="box" pos="-0.69 0 0.19" size="0.06 0.26 0.12"/>

      <site name="thrust" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
      <camera name="onboard" pos="0.42 0 -0.04" xyaxes="0 -1 0 0.70710678 0 0.70710678" fovy="70"/>

      <body name="left_aileron" pos="-0.04 0.9925 0.06">
        <joint name="left_aileron" class="surface"/>
        <inertial pos="-0.026 0 0" mass="0.002" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="left_aileron" class="surface" pos="-0.0265 0 0" size="0.0265 0.1745 0.0065"/>
        <site name="left_aileron_trailing_edge" pos="-0.053 0 0"/>
      </body>
      <body name="right_aileron" pos="-0.04 -0.9925 0.06">
        <joint name="right_aileron" class="surface"/>
        <inertial pos="-0.026 0 0" mass="0.002" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="right_aileron" class="surface" pos="-0.0265 0 0" size="0.0265 0.1745 0.0065"/>
        <site name="right_aileron_trailing_edge" pos="-0.053 0 0"/>
      </body>
      <!-- One flaps channel drives both flap panels: the left panel is the actuated
           joint, the right panel follows it through an equality constraint. -->
      <body name="left_flap" pos="-0.04 0.40 0.06">
        <joint name="flaps" class="surface"/>
        <inertial pos="-0.038 0 0" mass="0.001" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="left_flap" class="surface" pos="-0.038 0 0" size="0.038 0.2295 0.008"/>
        <site name="flap_trailing_edge" pos="-0.076 0 0"/>
      </body>
      <body name="right_flap" pos="-0.04 -0.40 0.06">
        <joint name="right_flap" class="surface"/>
        <inertial pos="-0.038 0 0" mass="0.001" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="right_flap" class="surface" pos="-0.038 0 0" size="0.038 0.2295 0.008"/>
      </body>
      <body name="elevator" pos="-0.74 0 0.305">
        <joint name="elevator" class="surface"/>
        <inertial pos="-0.025 0 0" mass="0.002" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="elevator" class="surface" pos="-0.0255 0 0" size="0.0255 0.2285 0.006"/>
        <site name="elevator_trailing_edge" pos="-0.051 0 0"/>
      </body>
      <body name="rudder" pos="-0.745 0 0.19">
        <joint name="rudder" class="surface" axis="0 0 1"/>
        <inertial pos="-0.03 0 0" mass="0.002" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="rudder" class="surface" pos="-0.03 0 0" size="0.03 0.009 0.105"/>
        <site name="rudder_trailing_edge" pos="-0.06 0 0"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="flaps_linked" joint1="right_flap" joint2="flaps" polycoef="0 1 0 0 0" solref="0.008 1"/>
  </equality>

  <actuator>
    <position name="left_aileron" class="surface" joint="left_aileron"/>
    <position name="right_aileron" class="surface" joint="right_aileron"/>
    <position name="elevator" class="surface" joint="elevator"/>
    <position name="rudder" class="surface" joint="rudder"/>
    <position name="flaps" class="surface" joint="flaps"/>
    <!-- Pusher propeller: T = 14.7217 * throttle N along body +x through the CoM,
         with the identified first-order lag tau = 0.088 s (actuator activation). -->
    <general name="throttle" class="techpod" site="thrust" gear="1 0 0 0 0 0" ctrlrange="0 1"
             dyntype="filterexact" dynprm="0.088" gainprm="14.7217" actrange="0 1"/>
  </actuator>

  <keyframe>
    <!-- Resting on its belly at the runway threshold, engine off. -->
    <key name="rest" qpos="2 0 0.115 1 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0" act="0"/>
    <!-- Case 1 start of the paper: (-25, 0, 12) m, 10 m/s along +x, pitched to the level-flight trim. -->
    <key name="case1" qpos="-25 0 12 0.99840 0 -0.05645 0 -0.35 -0.35 -0.35 -0.35 -0.35 0"
         qvel="10 0 0 0 0 0 0 0 0 0 0 0" ctrl="-0.35 -0.35 -0.35 0 -0.35 0.25" act="0.25"/>
  </keyframe>
</mujoco>
