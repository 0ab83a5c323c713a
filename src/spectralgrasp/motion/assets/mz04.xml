<!--
  NACHI MZ04-class 6-axis arm with a downward suction tool (SpectralGrasp).

  Kinematics: standard DH, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), joint angles in the
  controller's (teach pendant's) convention, no offsets:
      i   d (mm)  a (mm)  alpha
      1   340     0       +90
      2   0       260     0
      3   0       25      +90
      4   280     0       -90
      5   0       0       +90
      6   72      0       0
  Source: docs/reference-data.md ("Arm: NACHI MZ04 class"), which cites the
  RobotKinematics project, docs/preset_references/nachi-mz04d.md (fit to 21 teach-pendant poses,
  <= 0.035 mm). Each body below sits at frame i-1 of the DH chain, its hinge about local z; its
  child is at pos = (a_i, 0, d_i), quat = Rx(alpha_i). Lengths in metres (MuJoCo), angles as quats
  and joint ranges in radians (compiler angle="radian"), so attaching this model into a scene with
  another angle unit does not change it.

  Joint ranges (deg): J1 +-170, J2 -145/+90, J3 -125/+280, J4 +-190, J5 +-120, J6 +-360.
  Masses/inertias are assumptions (about 26 kg in all, what a 4 kg-payload arm of this size
  weighs), good enough for a position-controlled simulation, not for dynamics identification.
  Gearbox inertia as joint armature (assumed: 0.3 kg m^2 at J1-J3, 0.05 at J4-J6). Every body is
  gravity-compensated (gravcomp = 1), as a real controller does, so the servos only track.
  Position servos: kp = 3000 N m/rad, kv about critical for the armature (60 / 25 N m s/rad),
  stable with MuJoCo's default Euler integrator at a 2 ms step. MuJoCo's position actuator damps
  the joint's absolute velocity; send ctrl = q_ref + (kv / kp) qdot_ref (arm.position_command) to
  get PD on the tracking error with velocity feed-forward.
  Geoms are visual (contype = conaffinity = 0): the cell decides what collides.

  Sites: "flange" (J6 flange centre, z out of the flange) and "tool" (the suction cup's face,
  tool_length along the flange z; arm.py sets its length). Tool pointing down = site z = -world z.
-->
<mujoco model="mz04">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="mz04">
      <joint damping="0.5" armature="0.3" limited="true"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.92 0.92 0.90 1"/>
      <position kp="3000" kv="60"/>
      <default class="mz04_wrist">
        <joint armature="0.05"/>
        <position kp="3000" kv="25"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="base" gravcomp="1" childclass="mz04">
      <geom name="base_geom" type="cylinder" size="0.075 0.05" pos="0 0 0.05" rgba="0.3 0.3 0.32 1"/>
      <body name="link1" gravcomp="1">
        <inertial pos="0 0 0.22" mass="8" diaginertia="0.06 0.06 0.03"/>
        <joint name="J1" axis="0 0 1" range="-2.96706 2.96706"/>
        <geom name="link1_geom" size="0.06" fromto="0 0 0.1 0 0 0.30"/>
        <body name="link2" gravcomp="1" pos="0 0 0.340" quat="0.70710678 0.70710678 0 0">
          <inertial pos="0.13 0 0" mass="7" diaginertia="0.01 0.05 0.05"/>
          <joint name="J2" axis="0 0 1" range="-2.53073 1.57080"/>
          <geom name="link2_joint" type="cylinder" size="0.065 0.06" rgba="0.85 0.85 0.82 1"/>
          <geom name="link2_geom" size="0.05" fromto="0 0 0 0.260 0 0"/>
          <body name="link3" gravcomp="1" pos="0.260 0 0">
            <inertial pos="0.02 0 0" mass="5" diaginertia="0.01 0.01 0.01"/>
            <joint name="J3" axis="0 0 1" range="-2.18166 4.88692"/>
            <geom name="link3_geom" type="cylinder" size="0.055 0.055" rgba="0.85 0.85 0.82 1"/>
            <body name="link4" gravcomp="1" pos="0.025 0 0" quat="0.70710678 0.70710678 0 0">
              <inertial pos="0 0 0.15" mass="3.5" diaginertia="0.02 0.02 0.004"/>
              <joint name="J4" class="mz04_wrist" axis="0 0 1" range="-3.31613 3.31613"/>
              <geom name="link4_geom" size="0.04" fromto="0 0 0.02 0 0 0.24"/>
              <body name="link5" gravcomp="1" pos="0 0 0.280" quat="0.70710678 -0.70710678 0 0">
                <inertial pos="0 0 0" mass="1.5" diaginertia="0.002 0.002 0.002"/>
                <joint name="J5" class="mz04_wrist" axis="0 0 1" range="-2.09440 2.09440"/>
                <geom name="link5_geom" type="cylinder" size="0.04 0.04" rgba="0.85 0.85 0.82 1"/>
                <body name="link6" gravcomp="1" quat="0.70710678 0.70710678 0 0">
                  <inertial pos="0 0 0.06" mass="0.8" diaginertia="0.001 0.001 0.001"/>
                  <joint name="J6" class="mz04_wrist" axis="0 0 1" range="-6.28319 6.28319"/>
                  <geom name="link6_geom" size="0.03" fromto="0 0 0.03 0 0 0.068"/>
                  <site name="flange" pos="0 0 0.072" size="0.005" rgba="1 0 0 1"/>
                  <body name="tool" gravcomp="1" pos="0 0 0.072">
                    <inertial pos="0 0 0.05" mass="0.3" diaginertia="0.0003 0.0003 0.0002"/>
                    <geom name="tool_stem" type="cylinder" size="0.012 0.05" pos="0 0 0.05" rgba="0.2 0.2 0.2 1"/>
                    <geom name="tool_cup" type="cylinder" size="0.015 0.004" pos="0 0 0.096" rgba="0.1 0.4 0.8 1"/>
                    <site name="tool" pos="0 0 0.100" size="0.004" rgba="0 1 0 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="J1" joint="J1" class="mz04" ctrlrange="-2.96706 2.96706"/>
    <position name="J2" joint="J2" class="mz04" ctrlrange="-2.53073 1.57080"/>
    <position name="J3" joint="J3" class="mz04" ctrlrange="-2.18166 4.88692"/>
    <position name="J4" joint="J4" class="mz04_wrist" ctrlrange="-3.31613 3.31613"/>
    <position name="J5" joint="J5" class="mz04_wrist" ctrlrange="-2.09440 2.09440"/>
    <position name="J6" joint="J6" class="mz04_wrist" ctrlrange="-6.28319 6.28319"/>
  </actuator>
</mujoco>
