<!--
  Franka Emika Panda (7-DoF) with the Franka Hand parallel gripper, primitive geoms only.

  Kinematics: Franka's published modified-DH parameters (d1=0.333, d3=0.316, a4=0.0825,
  a5=-0.0825, d5=0.384, a7=0.088, flange d=0.107, hand rotated -45 deg about the flange z),
  written as body offsets the same way as mujoco_menagerie/franka_emika_panda. Joint limits and
  torque limits (87 N m joints 1-4, 12 N m joints 5-7) from Franka's datasheet; fingers 0-0.04 m
  each (0.08 m stroke), TCP 0.1034 m from the flange. Link masses approximate the menagerie ones.

  Conventions
  - `base` site: robot base origin (world origin in this file; scenes place the robot).
  - `p0`: flange (hand origin); `p1`: centre between the fingertip pads (TCP).
    Both share the manipulator frame: z along the approach direction, x along the finger
    closing direction (the hand's y axis, along which the fingers slide).
  - Only the finger pads collide (contype=2 conaffinity=1): they touch ordinary objects
    (contype=1 conaffinity=1) and the table but never each other or the arm. Arm links are visual.
  - Gravity compensation (gravcomp=1) on every body, like Franka's own controller; position
    actuators then track without gravity sag. Damping sits on the joints (implicit in Euler).
  - One command slot for the hand: finger_joint1; finger_joint2 follows it by <equality>.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="panda_white" rgba="0.95 0.95 0.95 1" specular="0.3" shininess="0.3"/>
    <material name="panda_grey" rgba="0.55 0.56 0.58 1" specular="0.3" shininess="0.3"/>
    <material name="panda_black" rgba="0.15 0.15 0.15 1" specular="0.3" shininess="0.3"/>
    <material name="panda_pad" rgba="0.25 0.25 0.28 1"/>
  </asset>

  <default>
    <default class="panda">
      <joint type="hinge" limited="true" axis="0 0 1" armature="0.1" damping="10"/>
      <geom contype="0" conaffinity="0" group="0" material="panda_white" rgba="0.95 0.95 0.95 1"/>
      <site group="4" size="0.008" rgba="1 0 0 1"/>
      <position ctrllimited="true" forcelimited="true"/>
      <default class="panda_grey">
        <geom material="panda_grey" rgba="0.55 0.56 0.58 1"/>
      </default>
      <default class="panda_black">
        <geom material="panda_black" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" armature="0.05" damping="20"/>
      </default>
      <!-- pads: condim 3 (sliding friction; torsional friction not needed: issue 19) -->
      <default class="pad">
        <geom type="box" contype="2" conaffinity="1" condim="3" friction="1.5 0.01 0.001"
              solref="0.01 1" solimp="0.95 0.99 0.001" material="panda_pad" rgba="0.25 0.25 0.28 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda" gravcomp="1">
      <site name="base" pos="0 0 0"/>
      <geom name="link0_box" type="box" pos="-0.05 0 0.04" size="0.11 0.08 0.04" class="panda_grey" mass="2.0"/>
      <geom name="link0_col" type="capsule" fromto="0 0 0.08 0 0 0.15" size="0.06" mass="0.6"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="joint1" range="-2.8973 2.8973" damping="40"/>
        <geom name="link1_geom" type="capsule" fromto="0 0 -0.17 0 0 0" size="0.06" mass="4.97"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <joint name="joint2" range="-1.7628 1.7628" damping="40"/>
          <geom name="link2_geom" type="capsule" fromto="0 0 0 0 -0.18 0" size="0.06" mass="0.65"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <joint name="joint3" range="-2.8973 2.8973" damping="30"/>
            <geom name="link3_geom" type="capsule" fromto="0 0 -0.13 0 0 0" size="0.055" mass="2.5"/>
            <geom name="link3_elbow" type="capsule" fromto="0 0 0 0.0825 0 0" size="0.05" class="panda_black" mass="0.73"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <joint name="joint4" range="-3.0718 -0.0698" damping="30"/>
              <geom name="link4_geom" type="capsule" fromto="0 0 0 -0.0825 0.09 0" size="0.05" mass="3.59"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <joint name="joint5" range="-2.8973 2.8973" damping="7"/>
                <geom name="link5_forearm" type="capsule" fromto="0 0 -0.29 0 0 -0.05" size="0.045" mass="1.0"/>
                <geom name="link5_wrist" type="capsule" fromto="0 0 -0.05 0 0 0" size="0.05" class="panda_grey" mass="0.23"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <joint name="joint6" range="-0.0175 3.7525" damping="7"/>
                  <geom name="link6_geom" type="capsule" fromto="0 0 0 0.088 0 0" size="0.045" mass="1.67"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <joint name="joint7" range="-2.8973 2.8973" damping="7"/>
                    <geom name="link7_geom" type="capsule" fromto="0 0 -0.03 0 0 0.09" size="0.04" class="panda_black" mass="0.74"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <site name="p0" pos="0 0 0" xyaxes="0 1 0 -1 0 0"/>
                      <site name="p1" pos="0 0 0.1034" xyaxes="0 1 0 -1 0 0" rgba="0 1 0 1"/>
                      <geom name="hand_body" type="box" pos="0 0 0.03" size="0.025 0.1 0.028" mass="0.68"/>
                      <geom name="hand_camera_mount" type="box" pos="0.045 0 0.025" size="0.012 0.02 0.012" class="panda_black" mass="0.05"/>
                      <camera name="wrist_cam" pos="0.05 0 0.045" xyaxes="0 1 0 0.946 0 0.325" fovy="70"/>
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <joint name="finger_joint1" class="finger"/>
                        <geom name="left_finger_geom" type="box" pos="0 0.012 0.027" size="0.0095 0.006 0.027" class="panda_black" mass="0.012"/>
                        <geom name="left_pad" class="pad" pos="0 0.0076 0.045" size="0.0088 0.0076 0.009" mass="0.003"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1" gravcomp="1">
                        <joint name="finger_joint2" class="finger"/>
                        <geom name="right_finger_geom" type="box" pos="0 0.012 0.027" size="0.0095 0.006 0.027" class="panda_black" mass="0.012"/>
                        <geom name="right_pad" class="pad" pos="0 0.0076 0.045" size="0.0088 0.0076 0.009" mass="0.003"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="finger_coupling" joint1="finger_joint2" joint2="finger_joint1"
           solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <position name="joint1" joint="joint1" class="panda" kp="1000" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="joint2" joint="joint2" class="panda" kp="1000" ctrlrange="-1.7628 1.7628" forcerange="-87 87"/>
    <position name="joint3" joint="joint3" class="panda" kp="750" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="joint4" joint="joint4" class="panda" kp="750" ctrlrange="-3.0718 -0.0698" forcerange="-87 87"/>
    <position name="joint5" joint="joint5" class="panda" kp="300" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="joint6" joint="joint6" class="panda" kp="300" ctrlrange="-0.0175 3.7525" forcerange="-12 12"/>
    <position name="joint7" joint="joint7" class="panda" kp="300" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="finger_joint1" joint="finger_joint1" class="panda" kp="1000" ctrlrange="0 0.04" forcerange="-70 70"/>
  </actuator>
</mujoco>
