<!--
  ALOHA-style bimanual rig: two ViperX 300 6DOF (vx300s) arms with parallel-jaw grippers,
  primitive geoms only.

  Kinematics and joint limits from the Trossen/Interbotix vx300s description as used by ALOHA
  (mujoco_menagerie/aloha): base->waist 0.079 m, waist->shoulder 0.04805 m, shoulder->elbow
  (0.05955, 0, 0.3) m, elbow->forearm roll 0.2 m, ->wrist angle 0.1 m, ->wrist rotate 0.069744 m.
  Joint order per arm: waist (yaw, z), shoulder (pitch, y), elbow (pitch, y), forearm_roll (x),
  wrist_angle (pitch, y), wrist_rotate (roll, x). Gains, damping and armature follow the
  system-identified menagerie values (gravity compensated here instead of frictionloss).
  Gripper: two fingers sliding on a 12 cm rail, 0-0.041 m each from the rail centre (the real
  robot's software limits are 0.002-0.037 m); the second finger mirrors the first by <equality>.

  Rig convention (same as ALOHA / menagerie): the `base` site is the rig origin, the centre of the
  table top between the arms; z up; +x points from the left arm to the right arm; the operator
  stands at -y. The left arm is mounted at (-0.469, -0.019, 0.02) facing +x; the right arm at
  (+0.469, -0.019, 0.02) rotated 180 deg about z, facing -x. Both arms are children of `rig`.

  Sites per arm `<side>_p0` (wrist rotate axis = flange) and `<side>_p1` (centre between the
  finger pads); frame: z along the approach direction, x along the finger closing direction.
  `<side>_wrist_cam` sits above each gripper looking along the approach axis, 30 deg down at the
  fingers (fovy 58, like ALOHA's RealSense D405 wrist cameras).
  Only the finger pads collide (contype=2 conaffinity=1: with objects and the table, never with
  each other). Names use '_' (not '/'), because dm_control.mjcf reserves '/' for scoping.
-->
<mujoco model="aloha">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="vx_black" rgba="0.12 0.12 0.12 1" specular="0.3" shininess="0.3"/>
    <material name="vx_grey" rgba="0.45 0.45 0.47 1" specular="0.3" shininess="0.3"/>
    <material name="vx_red" rgba="0.6 0.15 0.12 1" specular="0.3" shininess="0.3"/>
    <material name="vx_pad" rgba="0.85 0.85 0.8 1"/>
  </asset>

  <default>
    <default class="vx300s">
      <joint type="hinge" limited="true"/>
      <geom contype="0" conaffinity="0" group="0" material="vx_red" rgba="0.6 0.15 0.12 1"/>
      <site group="4" size="0.008" rgba="1 0 0 1"/>
      <position ctrllimited="true" forcelimited="true"/>
      <default class="vx_black">
        <geom material="vx_black" rgba="0.12 0.12 0.12 1"/>
      </default>
      <default class="vx_grey">
        <geom material="vx_grey" rgba="0.45 0.45 0.47 1"/>
      </default>
      <default class="vx_finger">
        <joint type="slide" range="0 0.041" armature="0.243" damping="40"/>
      </default>
      <!-- pads: condim 3 (sliding friction; torsional friction not needed: issue 19) -->
      <default class="vx_pad">
        <geom type="box" contype="2" conaffinity="1" condim="3" friction="1.5 0.01 0.001"
              solref="0.01 1" solimp="0.95 0.99 0.001" material="vx_pad" rgba="0.85 0.85 0.8 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="rig" childclass="vx300s">
      <site name="base" pos="0 0 0"/>

      <!-- left ViperX 300 6DOF arm -->
      <body name="left_base_link" pos="-0.469 -0.019 0.02" quat="1 0 0 0" gravcomp="1">
        <geom name="left_base_geom" type="box" pos="0 0 0.035" size="0.05 0.05 0.035" class="vx_black" mass="0.97"/>
        <body name="left_shoulder_link" pos="0 0 0.079" gravcomp="1">
          <joint name="left_waist" axis="0 0 1" range="-3.14158 3.14158" damping="5.76" armature="0.01"/>
          <geom name="left_shoulder_geom" type="capsule" fromto="0 0 -0.01 0 0 0.045" size="0.04" class="vx_black" mass="0.8"/>
          <body name="left_upper_arm_link" pos="0 0 0.04805" gravcomp="1">
            <joint name="left_shoulder" axis="0 1 0" range="-1.85005 1.25664" damping="20" armature="0.395"/>
            <geom name="left_upper_arm_geom" type="capsule" fromto="0 0 0 0 0 0.25" size="0.03" mass="0.6"/>
            <geom name="left_upper_arm_elbow" type="capsule" fromto="0 0 0.25 0.05955 0 0.3" size="0.03" mass="0.19"/>
            <body name="left_upper_forearm_link" pos="0.05955 0 0.3" gravcomp="1">
              <joint name="left_elbow" axis="0 1 0" range="-1.76278 1.6057" damping="18.49" armature="0.383"/>
              <geom name="left_upper_forearm_geom" type="capsule" fromto="0 0 0 0.2 0 0" size="0.028" mass="0.32"/>
              <body name="left_lower_forearm_link" pos="0.2 0 0" gravcomp="1">
                <joint name="left_forearm_roll" axis="1 0 0" range="-3.14158 3.14158" damping="6.78" armature="0.14"/>
                <geom name="left_lower_forearm_geom" type="capsule" fromto="0 0 0 0.1 0 0" size="0.026" class="vx_black" mass="0.41"/>
                <body name="left_wrist_link" pos="0.1 0 0" gravcomp="1">
                  <joint name="left_wrist_angle" axis="0 1 0" range="-1.8675 2.23402" damping="6.28" armature="0.008"/>
                  <geom name="left_wrist_geom" type="capsule" fromto="0 0 0 0.06 0 0" size="0.025" mass="0.115"/>
                  <body name="left_gripper_link" pos="0.069744 0 0" gravcomp="1">
                    <joint name="left_wrist_rotate" axis="1 0 0" range="-3.14158 3.14158" damping="1.2" armature="0.01"/>
                    <site name="left_p0" pos="0 0 0" xyaxes="0 1 0 0 0 1"/>
                    <site name="left_p1" pos="0.14 0 0" xyaxes="0 1 0 0 0 1" rgba="0 1 0 1"/>
                    <geom name="left_gripper_housing" type="box" pos="0.035 0 0" size="0.025 0.062 0.022" class="vx_black" mass="0.67"/>
                    <geom name="left_wrist_cam_mount" type="box" pos="0.025 0 0.04" size="0.012 0.021 0.012" class="vx_grey" mass="0.02"/>
                    <camera name="left_wrist_cam" pos="0.045 0 0.055" xyaxes="0 -1 0 0.501 0 0.865" fovy="58"/>
                    <body name="left_finger_link" pos="0.06 0 0" gravcomp="1">
                      <joint name="left_finger" class="vx_finger" axis="0 1 0"/>
                      <geom name="left_finger_geom" type="box" pos="0.045 0.011 0" size="0.045 0.004 0.012" class="vx_grey" mass="0.07"/>
                      <geom name="left_finger_pad" class="vx_pad" pos="0.08 0.004 0" size="0.018 0.004 0.012" mass="0.016"/>
                    </body>
                    <body name="left_finger_mimic_link" pos="0.06 0 0" gravcomp="1">
                      <joint name="left_finger_mimic" class="vx_finger" axis="0 -1 0"/>
                      <geom name="left_finger_mimic_geom" type="box" pos="0.045 -0.011 0" size="0.045 0.004 0.012" class="vx_grey" mass="0.07"/>
                      <geom name="left_finger_mimic_pad" class="vx_pad" pos="0.08 -0.004 0" size="0.018 0.004 0.012" mass="0.016"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right ViperX 300 6DOF arm -->
      <body name="right_base_link" pos="0.469 -0.019 0.02" quat="0 0 0 1" gravcomp="1">
        <geom name="right_base_geom" type="box" pos="0 0 0.035" size="0.05 0.05 0.035" class="vx_black" mass="0.97"/>
        <body name="right_shoulder_link" pos="0 0 0.079" gravcomp="1">
          <joint name="right_waist" axis="0 0 1" range="-3.14158 3.14158" damping="5.76" armature="0.01"/>
          <geom name="right_shoulder_geom" type="capsule" fromto="0 0 -0.01 0 0 0.045" size="0.04" class="vx_black" mass="0.8"/>
          <body name="right_upper_arm_link" pos="0 0 0.04805" gravcomp="1">
            <joint name="right_shoulder" axis="0 1 0" range="-1.85005 1.25664" damping="20" armature="0.395"/>
            <geom name="right_upper_arm_geom" type="capsule" fromto="0 0 0 0 0 0.25" size="0.03" mass="0.6"/>
            <geom name="right_upper_arm_elbow" type="capsule" fromto="0 0 0.25 0.05955 0 0.3" size="0.03" mass="0.19"/>
            <body name="right_upper_forearm_link" pos="0.05955 0 0.3" gravcomp="1">
              <joint name="right_elbow" axis="0 1 0" range="-1.76278 1.6057" damping="18.49" armature="0.383"/>
              <geom name="right_upper_forearm_geom" type="capsule" fromto="0 0 0 0.2 0 0" size="0.028" mass="0.32"/>
              <body name="right_lower_forearm_link" pos="0.2 0 0" gravcomp="1">
                <joint name="right_forearm_roll" axis="1 0 0" range="-3.14158 3.14158" damping="6.78" armature="0.14"/>
                <geom name="right_lower_forearm_geom" type="capsule" fromto="0 0 0 0.1 0 0" size="0.026" class="vx_black" mass="0.41"/>
                <body name="right_wrist_link" pos="0.1 0 0" gravcomp="1">
                  <joint name="right_wrist_angle" axis="0 1 0" range="-1.8675 2.23402" damping="6.28" armature="0.008"/>
                  <geom name="right_wrist_geom" type="capsule" fromto="0 0 0 0.06 0 0" size="0.025" mass="0.115"/>
                  <body name="right_gripper_link" pos="0.069744 0 0" gravcomp="1">
                    <joint name="right_wrist_rotate" axis="1 0 0" range="-3.14158 3.14158" damping="1.2" armature="0.01"/>
                    <site name="right_p0" pos="0 0 0" xyaxes="0 1 0 0 0 1"/>
                    <site name="right_p1" pos="0.14 0 0" xyaxes="0 1 0 0 0 1" rgba="0 1 0 1"/>
                    <geom name="right_gripper_housing" type="box" pos="0.035 0 0" size="0.025 0.062 0.022" class="vx_black" mass="0.67"/>
                    <geom name="right_wrist_cam_mount" type="box" pos="0.025 0 0.04" size="0.012 0.021 0.012" class="vx_grey" mass="0.02"/>
                    <camera name="right_wrist_cam" pos="0.045 0 0.055" xyaxes="0 -1 0 0.501 0 0.865" fovy="58"/>
                    <body name="right_finger_link" pos="0.06 0 0" gravcomp="1">
                      <joint name="right_finger" class="vx_finger" axis="0 1 0"/>
                      <geom name="right_finger_geom" type="box" pos="0.045 0.011 0" size="0.045 0.004 0.012" class="vx_grey" mass="0.07"/>
                      <geom name="right_finger_pad" class="vx_pad" pos="0.08 0.004 0" size="0.018 0.004 0.012" mass="0.016"/>
                    </body>
                    <body name="right_finger_mimic_link" pos="0.06 0 0" gravcomp="1">
                      <joint name="right_finger_mimic" class="vx_finger" axis="0 -1 0"/>
                      <geom name="right_finger_mimic_geom" type="box" pos="0.045 -0.011 0" size="0.045 0.004 0.012" class="vx_grey" mass="0.07"/>
                      <geom name="right_finger_mimic_pad" class="vx_pad" pos="0.08 -0.004 0" size="0.018 0.004 0.012" mass="0.016"/>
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
    <joint name="left_finger_coupling" joint1="left_finger_mimic" joint2="left_finger" solref="0.01 1" solimp="0.95 0.99 0.001"/>
    <joint name="right_finger_coupling" joint1="right_finger_mimic" joint2="right_finger" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <position name="left_waist" joint="left_waist" kp="43" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
    <position name="left_shoulder" joint="left_shoulder" kp="265" ctrlrange="-1.85005 1.25664" forcerange="-144 144"/>
    <position name="left_elbow" joint="left_elbow" kp="227" ctrlrange="-1.76278 1.6057" forcerange="-59 59"/>
    <position name="left_forearm_roll" joint="left_forearm_roll" kp="78" ctrlrange="-3.14158 3.14158" forcerange="-22 22"/>
    <position name="left_wrist_angle" joint="left_wrist_angle" kp="37" ctrlrange="-1.8675 2.23402" forcerange="-35 35"/>
    <position name="left_wrist_rotate" joint="left_wrist_rotate" kp="10.4" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
    <position name="left_finger" joint="left_finger" kp="2000" ctrlrange="0 0.041" forcerange="-40 40"/>
    <position name="right_waist" joint="right_waist" kp="43" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
    <position name="right_shoulder" joint="right_shoulder" kp="265" ctrlrange="-1.85005 1.25664" forcerange="-144 144"/>
    <position name="right_elbow" joint="right_elbow" kp="227" ctrlrange="-1.76278 1.6057" forcerange="-59 59"/>
    <position name="right_forearm_roll" joint="right_forearm_roll" kp="78" ctrlrange="-3.14158 3.14158" forcerange="-22 22"/>
    <position name="right_wrist_angle" joint="right_wrist_angle" kp="37" ctrlrange="-1.8675 2.23402" forcerange="-35 35"/>
    <position name="right_wrist_rotate" joint="right_wrist_rotate" kp="10.4" ctrlrange="-3.14158 3.14158" forcerange="-35 35"/>
    <position name="right_finger" joint="right_finger" kp="2000" ctrlrange="0 0.041" forcerange="-40 40"/>
  </actuator>
</mujoco>
