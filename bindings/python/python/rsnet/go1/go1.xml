<!--
  Unitree Go1, articulated, for MuJoCo (>= 3.0): this project's own model, written from
  Unitree's published figures; no file of the sources is copied.

  Sources (read 2026-12-22):
  - unitreerobotics/unitree_ros, robots/go1_description/xacro/const.xacro and leg.xacro
    (commit d6f13aad): link masses, centres of mass and inertias (trunk 5.204 kg, hip 0.591,
    thigh 0.92, calf 0.135862, foot 0.06, three rotors of 0.089 kg per leg: 13.1 kg in all),
    hips at (+-0.1881, +-0.04675, 0), thigh joint 0.08 m outward, thigh and calf 0.213 m,
    foot radius 0.02 m, joint ranges (hip +-0.863, thigh -0.686..4.501, calf -2.818..-0.888 rad),
    motor torque limits (hip, thigh 23.7 N m; calf 35.55 N m), collision box sizes.
    The left/right and front/hind mirroring of centres of mass and products of inertia
    follows leg.xacro (mirror = +1 left, -1 right; front_hind = +1 front, -1 hind).
  - google-deepmind/mujoco_menagerie, unitree_go1/go1.xml (BSD-3): the MuJoCo-side choices
    this model also makes, stated as borrowed settings, not Unitree figures: elliptic cones
    with a raised impratio, joint armature 0.01 (reflected rotor inertia), joint damping and
    friction loss of the same order.
  Own choices: motors (torque actuators, gear 1) instead of position servos, because the
  controller computes torques (stance J^T(-f), swing joint PD); condim 3 point contacts on
  the feet; only feet, links and trunk collide with the ground (no self-collision);
  ground geoms carry priority 1 so that *their* friction is the contact's (one friction
  per ground geom); a trunk camera pitched 45 degrees down at the ground ahead.
  Legs in Unitree's order FR, FL, RR, RL; joints per leg hip (abduction, x), thigh (y),
  calf (knee, y).
-->
<mujoco model="go1_rsnet">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" cone="elliptic" impratio="100" integrator="implicitfast"/>

  <default>
    <default class="go1">
      <joint axis="0 1 0" damping="0.5" armature="0.01" frictionloss="0.1"/>
      <motor ctrlrange="-23.7 23.7"/>
      <geom contype="2" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" rgba="0.15 0.15 0.15 1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863"/>
      </default>
      <default class="hip">
        <joint range="-0.686 4.501"/>
      </default>
      <default class="knee">
        <joint range="-2.818 -0.888"/>
        <motor ctrlrange="-35.55 35.55"/>
      </default>
      <default class="link">
        <geom group="1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" rgba="0.4 0.4 0.4 1"/>
      </default>
    </default>
    <default class="ground">
      <geom contype="1" conaffinity="1" condim="3" priority="1" friction="1.0 0.005 0.0001"/>
    </default>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.45 0.45 0.45" rgb2="0.55 0.55 0.55"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <!-- The default ground: high friction (asphalt-like); tasks change it or add geoms of class "ground". -->
    <geom name="floor" class="ground" type="plane" size="0 0 0.05" material="grid"/>
    <body name="trunk" pos="0 0 0.33" childclass="go1">
      <freejoint name="root"/>
      <inertial pos="0.0223 0.002 -0.0005" mass="5.204"
        fullinertia="0.0168128557 0.063009565 0.0716547275 -0.0002296769 -0.0002945293 -0.0000418731"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057" rgba="0.2 0.2 0.25 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <!-- Looks along +x, pitched 45 degrees down (xyaxes: image right = -y, image up = (sin, 0, cos) of 45 deg): sees the ground from 0.06 m to 2 m ahead. -->
      <camera name="ground_cam" pos="0.2 0 0.03" xyaxes="0 -1 0 0.7071 0 0.7071" fovy="70"/>
      <camera name="side" mode="trackcom" pos="0.3 -1.4 0.35" xyaxes="1 0 0 0 0.25 1"/>
      <!-- FR leg -->
      <body name="FR_hip_rotor" pos="0.11215 -0.04675 0">
        <inertial pos="0 0 0" mass="0.089" diaginertia="0.000111842 0.000059647 0.000059647"/>
      </body>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.005657 0.008752 -0.000102" mass="0.591"
          fullinertia="0.000334008405 0.000619101213 0.00040057614 1.0826066e-05 1.290732e-06 -1.643194e-06"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom class="link" type="cylinder" size="0.046 0.02" pos="0 -0.08 0" zaxis="0 1 0"/>
        <body name="FR_thigh_rotor" pos="0 0.00015 0">
          <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
        </body>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92"
            fullinertia="0.004431760472 0.004485671726 0.000740309489 -5.7496807e-05 -0.000218457134 -0.000572001265"/>
          <joint name="FR_thigh_joint" class="hip"/>
          <geom class="link" type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FR_calf_rotor" pos="0 0.03235 0">
            <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
          </body>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.006197 0.001408 -0.116695" mass="0.135862"
              fullinertia="0.001088793059 0.001100428748 0.000024787446 -0.000000255679 0.000007117814 0.000002077264"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom class="link" type="box" size="0.008 0.008 0.09" pos="0 0 -0.1"/>
            <body name="FR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="FR_foot" class="foot"/>
              <site name="FR_foot" size="0.005"/>
            </body>
          </body>
        </body>
      </body>
      <!-- FL leg -->
      <body name="FL_hip_rotor" pos="0.11215 0.04675 0">
        <inertial pos="0 0 0" mass="0.089" diaginertia="0.000111842 0.000059647 0.000059647"/>
      </body>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.005657 -0.008752 -0.000102" mass="0.591"
          fullinertia="0.000334008405 0.000619101213 0.00040057614 -1.0826066e-05 1.290732e-06 1.643194e-06"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom class="link" type="cylinder" size="0.046 0.02" pos="0 0.08 0" zaxis="0 1 0"/>
        <body name="FL_thigh_rotor" pos="0 -0.00015 0">
          <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
        </body>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92"
            fullinertia="0.004431760472 0.004485671726 0.000740309489 5.7496807e-05 -0.000218457134 0.000572001265"/>
          <joint name="FL_thigh_joint" class="hip"/>
          <geom class="link" type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FL_calf_rotor" pos="0 -0.03235 0">
            <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
          </body>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.006197 0.001408 -0.116695" mass="0.135862"
              fullinertia="0.001088793059 0.001100428748 0.000024787446 -0.000000255679 0.000007117814 0.000002077264"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom class="link" type="box" size="0.008 0.008 0.09" pos="0 0 -0.1"/>
            <body name="FL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="FL_foot" class="foot"/>
              <site name="FL_foot" size="0.005"/>
            </body>
          </body>
        </body>
      </body>
      <!-- RR leg -->
      <body name="RR_hip_rotor" pos="-0.11215 -0.04675 0">
        <inertial pos="0 0 0" mass="0.089" diaginertia="0.000111842 0.000059647 0.000059647"/>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.005657 0.008752 -0.000102" mass="0.591"
          fullinertia="0.000334008405 0.000619101213 0.00040057614 -1.0826066e-05 -1.290732e-06 -1.643194e-06"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom class="link" type="cylinder" size="0.046 0.02" pos="0 -0.08 0" zaxis="0 1 0"/>
        <body name="RR_thigh_rotor" pos="0 0.00015 0">
          <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
        </body>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92"
            fullinertia="0.004431760472 0.004485671726 0.000740309489 -5.7496807e-05 -0.000218457134 -0.000572001265"/>
          <joint name="RR_thigh_joint" class="hip"/>
          <geom class="link" type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RR_calf_rotor" pos="0 0.03235 0">
            <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
          </body>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.006197 0.001408 -0.116695" mass="0.135862"
              fullinertia="0.001088793059 0.001100428748 0.000024787446 -0.000000255679 0.000007117814 0.000002077264"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom class="link" type="box" size="0.008 0.008 0.09" pos="0 0 -0.1"/>
            <body name="RR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="RR_foot" class="foot"/>
              <site name="RR_foot" size="0.005"/>
            </body>
          </body>
        </body>
      </body>
      <!-- RL leg -->
      <body name="RL_hip_rotor" pos="-0.11215 0.04675 0">
        <inertial pos="0 0 0" mass="0.089" diaginertia="0.000111842 0.000059647 0.000059647"/>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.005657 -0.008752 -0.000102" mass="0.591"
          fullinertia="0.000334008405 0.000619101213 0.00040057614 1.0826066e-05 -1.290732e-06 1.643194e-06"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom class="link" type="cylinder" size="0.046 0.02" pos="0 0.08 0" zaxis="0 1 0"/>
        <body name="RL_thigh_rotor" pos="0 -0.00015 0">
          <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
        </body>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92"
            fullinertia="0.004431760472 0.004485671726 0.000740309489 5.7496807e-05 -0.000218457134 0.000572001265"/>
          <joint name="RL_thigh_joint" class="hip"/>
          <geom class="link" type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RL_calf_rotor" pos="0 -0.03235 0">
            <inertial pos="0 0 0" mass="0.089" diaginertia="0.000059647 0.000111842 0.000059647"/>
          </body>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.006197 0.001408 -0.116695" mass="0.135862"
              fullinertia="0.001088793059 0.001100428748 0.000024787446 -0.000000255679 0.000007117814 0.000002077264"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom class="link" type="box" size="0.008 0.008 0.09" pos="0 0 -0.1"/>
            <body name="RL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="RL_foot" class="foot"/>
              <site name="RL_foot" size="0.005"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip_joint" class="go1"/>
    <motor name="FR_thigh" joint="FR_thigh_joint" class="go1"/>
    <motor name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <motor name="FL_hip" joint="FL_hip_joint" class="go1"/>
    <motor name="FL_thigh" joint="FL_thigh_joint" class="go1"/>
    <motor name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <motor name="RR_hip" joint="RR_hip_joint" class="go1"/>
    <motor name="RR_thigh" joint="RR_thigh_joint" class="go1"/>
    <motor name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <motor name="RL_hip" joint="RL_hip_joint" class="go1"/>
    <motor name="RL_thigh" joint="RL_thigh_joint" class="go1"/>
    <motor name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>
</mujoco>
