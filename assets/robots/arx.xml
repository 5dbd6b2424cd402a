<!--
  ARX-style bimanual rig: two ARX5 (ARX L5) 6-DoF arms with parallel grippers, primitive geoms
  only. Used for zero-shot transfer from `aloha`: same mounting, different kinematics.

  Kinematics and joint limits from ARX's L5 description (mujoco_menagerie/arx_l5): base->yaw
  0.0565 m, yaw->shoulder (0.02, 0, 0.047) m, upper arm 0.264 m (pointing backwards at q=0,
  i.e. the arm is folded at the zero pose like the real robot), forearm (0.245, 0, -0.06) m,
  wrist pitch->yaw (0.0739, 0, -0.0834) m, yaw->roll (0.0253, 0, 0.0834) m, fingers 0.0866 m
  past the roll axis. Joint order per arm: base_yaw (z), shoulder_pitch (y), elbow_pitch (y),
  wrist_pitch (y), wrist_yaw (z), wrist_roll (x) - versus ALOHA's yaw, pitch, pitch, ROLL, pitch,
  roll - and shorter links (0.264/0.245 m against 0.30/0.30 m). Gains follow menagerie (kp 80/80/
  80/40/10/10) with kv moved onto joint damping; gravity compensated. Gripper 0-0.044 m per
  finger, the second finger mirrors the first by <equality>.

  Rig convention: identical to aloha.xml. The `base` site is the rig origin (table-top centre);
  z up; +x from the left arm to the right arm; left arm at (-0.469, -0.019, 0.02) facing +x,
  right arm at (+0.469, -0.019, 0.02) rotated 180 deg about z. Sites per arm `<side>_p0` (wrist
  roll axis) and `<side>_p1` (centre between the finger pads); frame: z along the approach
  direction, x along the finger closing direction. Only the finger pads collide (contype=2
  conaffinity=1). Names use '_' (not '/'), because dm_control.mjcf reserves '/' for scoping.
  `<side>_wrist_cam` sits above each gripper looking along the approach axis, 35 deg down at the
  fingers (fovy 58).
-->
<mujoco model="arx">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="arx_black" rgba="0.1 0.1 0.1 1" specular="0.3" shininess="0.3"/>
    <material name="arx_grey" rgba="0.5 0.5 0.52 1" specular="0.3" shininess="0.3"/>
    <material name="arx_pad" rgba="0.8 0.2 0.15 1"/>
  </asset>

  <default>
    <default class="arx5">
      <joint type="hinge" limited="true" armature="0.02"/>
      <geom contype="0" conaffinity="0" group="0" material="arx_black" rgba="0.1 0.1 0.1 1"/>
      <site group="4" size="0.008" rgba="1 0 0 1"/>
      <position ctrllimited="true" forcelimited="true"/>
      <default class="arx_grey">
        <geom material="arx_grey" rgba="0.5 0.5 0.52 1"/>
      </default>
      <default class="arx_finger">
        <joint type="slide" range="0 0.044" armature="0.05" damping="10"/>
      </default>
      <!-- pads: condim 3 (sliding friction; torsional friction not needed: issue 19) -->
      <default class="arx_pad">
        <geom type="box" contype="2" conaffinity="1" condim="3" friction="1.5 0.01 0.001"
              solref="0.01 1" solimp="0.95 0.99 0.001" material="arx_pad" rgba="0.8 0.2 0.15 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="rig" childclass="arx5">
      <site name="base" pos="0 0 0"/>

      <!-- left ARX5 arm -->
      <body name="left_base_link" pos="-0.469 -0.019 0.02" quat="1 0 0 0" gravcomp="1">
        <geom name="left_base_geom" type="box" pos="0 0 0.028" size="0.045 0.045 0.028" class="arx_grey" mass="0.5"/>
        <body name="left_link1" pos="0 0 0.0565" gravcomp="1">
          <joint name="left_base_yaw" axis="0 0 1" range="-3.14 3.14" damping="5"/>
          <geom name="left_link1_geom" type="capsule" fromto="0 0 0 0.02 0 0.047" size="0.032" mass="0.097"/>
          <body name="left_link2" pos="0.02 0 0.047" gravcomp="1">
            <joint name="left_shoulder_pitch" axis="0 1 0" range="0 3.14" damping="5"/>
            <geom name="left_link2_geom" type="capsule" fromto="0 0 0 -0.264 0 0" size="0.028" mass="1.2"/>
            <body name="left_link3" pos="-0.264 0 0" quat="0 1 0 0" gravcomp="1">
              <joint name="left_elbow_pitch" axis="0 1 0" range="0 3.14" damping="5"/>
              <geom name="left_link3_geom" type="capsule" fromto="0 0 0 0.245 0 -0.06" size="0.024" mass="0.84"/>
              <body name="left_link4" pos="0.245 0 -0.06" gravcomp="1">
                <joint name="left_wrist_pitch" axis="0 1 0" range="-1.7 1.7" damping="5"/>
                <geom name="left_link4_geom" type="capsule" fromto="0 0 0 0.073914 0 -0.083391" size="0.02" class="arx_grey" mass="0.124"/>
                <body name="left_link5" pos="0.073914 0 -0.083391" gravcomp="1">
                  <joint name="left_wrist_yaw" axis="0 0 1" range="-1.7 1.7" damping="1.5"/>
                  <geom name="left_link5_geom" type="capsule" fromto="0 0 0 0.025286 0 0.083391" size="0.028" mass="0.636"/>
                  <body name="left_link6" pos="0.025286 0 0.083391" quat="0 1 0 0" gravcomp="1">
                    <joint name="left_wrist_roll" axis="1 0 0" range="-3.14 3.14" damping="1.5"/>
                    <site name="left_p0" pos="0 0 0" xyaxes="0 1 0 0 0 1"/>
                    <site name="left_p1" pos="0.1366 0 0" xyaxes="0 1 0 0 0 1" rgba="0 1 0 1"/>
                    <geom name="left_gripper_housing" type="box" pos="0.045 0 0" size="0.035 0.048 0.022" mass="0.42"/>
                    <geom name="left_wrist_cam_mount" type="box" pos="0.03 0 0.04" size="0.012 0.02 0.012" class="arx_grey" mass="0.02"/>
                    <camera name="left_wrist_cam" pos="0.05 0 0.06" xyaxes="0 -1 0 0.569 0 0.822" fovy="58"/>
                    <body name="left_finger_link" pos="0.08657 0 0" gravcomp="1">
                      <joint name="left_finger" class="arx_finger" axis="0 1 0"/>
                      <geom name="left_finger_geom" type="box" pos="0.03 0.008 0" size="0.04 0.003 0.012" class="arx_grey" mass="0.05"/>
                      <geom name="left_finger_pad" class="arx_pad" pos="0.05 0.004 0" size="0.02 0.003 0.01" mass="0.015"/>
                    </body>
                    <body name="left_finger_mimic_link" pos="0.08657 0 0" gravcomp="1">
                      <joint name="left_finger_mimic" class="arx_finger" axis="0 -1 0"/>
                      <geom name="left_finger_mimic_geom" type="box" pos="0.03 -0.008 0" size="0.04 0.003 0.012" class="arx_grey" mass="0.05"/>
                      <geom name="left_finger_mimic_pad" class="arx_pad" pos="0.05 -0.004 0" size="0.02 0.003 0.01" mass="0.015"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right ARX5 arm -->
      <body name="right_base_link" pos="0.469 -0.019 0.02" quat="0 0 0 1" gravcomp="1">
        <geom name="right_base_geom" type="box" pos="0 0 0.028" size="0.045 0.045 0.028" class="arx_grey" mass="0.5"/>
        <body name="right_link1" pos="0 0 0.0565" gravcomp="1">
          <joint name="right_base_yaw" axis="0 0 1" range="-3.14 3.14" damping="5"/>
          <geom name="right_link1_geom" type="capsule" fromto="0 0 0 0.02 0 0.047" size="0.032" mass="0.097"/>
          <body name="right_link2" pos="0.02 0 0.047" gravcomp="1">
            <joint name="right_shoulder_pitch" axis="0 1 0" range="0 3.14" damping="5"/>
            <geom name="right_link2_geom" type="capsule" fromto="0 0 0 -0.264 0 0" size="0.028" mass="1.2"/>
            <body name="right_link3" pos="-0.264 0 0" quat="0 1 0 0" gravcomp="1">
              <joint name="right_elbow_pitch" axis="0 1 0" range="0 3.14" damping="5"/>
              <geom name="right_link3_geom" type="capsule" fromto="0 0 0 0.245 0 -0.06" size="0.024" mass="0.84"/>
              <body name="right_link4" pos="0.245 0 -0.06" gravcomp="1">
                <joint name="right_wrist_pitch" axis="0 1 0" range="-1.7 1.7" damping="5"/>
                <geom name="right_link4_geom" type="capsule" fromto="0 0 0 0.073914 0 -0.083391" size="0.02" class="arx_grey" mass="0.124"/>
                <body name="right_link5" pos="0.073914 0 -0.083391" gravcomp="1">
                  <joint name="right_wrist_yaw" axis="0 0 1" range="-1.7 1.7" damping="1.5"/>
                  <geom name="right_link5_geom" type="capsule" fromto="0 0 0 0.025286 0 0.083391" size="0.028" mass="0.636"/>
                  <body name="right_link6" pos="0.025286 0 0.083391" quat="0 1 0 0" gravcomp="1">
                    <joint name="right_wrist_roll" axis="1 0 0" range="-3.14 3.14" damping="1.5"/>
                    <site name="right_p0" pos="0 0 0" xyaxes="0 1 0 0 0 1"/>
                    <site name="right_p1" pos="0.1366 0 0" xyaxes="0 1 0 0 0 1" rgba="0 1 0 1"/>
                    <geom name="right_gripper_housing" type="box" pos="0.045 0 0" size="0.035 0.048 0.022" mass="0.42"/>
                    <geom name="right_wrist_cam_mount" type="box" pos="0.03 0 0.04" size="0.012 0.02 0.012" class="arx_grey" mass="0.02"/>
                    <camera name="right_wrist_cam" pos="0.05 0 0.06" xyaxes="0 -1 0 0.569 0 0.822" fovy="58"/>
                    <body name="right_finger_link" pos="0.08657 0 0" gravcomp="1">
                      <joint name="right_finger" class="arx_finger" axis="0 1 0"/>
                      <geom name="right_finger_geom" type="box" pos="0.03 0.008 0" size="0.04 0.003 0.012" class="arx_grey" mass="0.05"/>
                      <geom name="right_finger_pad" class="arx_pad" pos="0.05 0.004 0" size="0.02 0.003 0.01" mass="0.015"/>
                    </body>
                    <body name="right_finger_mimic_link" pos="0.08657 0 0" gravcomp="1">
                      <joint name="right_finger_mimic" class="arx_finger" axis="0 -1 0"/>
                      <geom name="right_finger_mimic_geom" type="box" pos="0.03 -0.008 0" size="0.04 0.003 0.012" class="arx_grey" mass="0.05"/>
                      <geom name="right_finger_mimic_pad" class="arx_pad" pos="0.05 -0.004 0" size="0.02 0.003 0.01" mass="0.015"/>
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
    <position name="left_base_yaw" joint="left_base_yaw" kp="80" ctrlrange="-3.14 3.14" forcerange="-30 30"/>
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" kp="80" ctrlrange="0 3.14" forcerange="-30 30"/>
    <position name="left_elbow_pitch" joint="left_elbow_pitch" kp="80" ctrlrange="0 3.14" forcerange="-30 30"/>
    <position name="left_wrist_pitch" joint="left_wrist_pitch" kp="40" ctrlrange="-1.7 1.7" forcerange="-15 15"/>
    <position name="left_wrist_yaw" joint="left_wrist_yaw" kp="10" ctrlrange="-1.7 1.7" forcerange="-5 5"/>
    <position name="left_wrist_roll" joint="left_wrist_roll" kp="10" ctrlrange="-3.14 3.14" forcerange="-5 5"/>
    <position name="left_finger" joint="left_finger" kp="500" ctrlrange="0 0.044" forcerange="-20 20"/>
    <position name="right_base_yaw" joint="right_base_yaw" kp="80" ctrlrange="-3.14 3.14" forcerange="-30 30"/>
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" kp="80" ctrlrange="0 3.14" forcerange="-30 30"/>
    <position name="right_elbow_pitch" joint="right_elbow_pitch" kp="80" ctrlrange="0 3.14" forcerange="-30 30"/>
    <position name="right_wrist_pitch" joint="right_wrist_pitch" kp="40" ctrlrange="-1.7 1.7" forcerange="-15 15"/>
    <position name="right_wrist_yaw" joint="right_wrist_yaw" kp="10" ctrlrange="-1.7 1.7" forcerange="-5 5"/>
    <position name="right_wrist_roll" joint="right_wrist_roll" kp="10" ctrlrange="-3.14 3.14" forcerange="-5 5"/>
    <position name="right_finger" joint="right_finger" kp="500" ctrlrange="0 0.044" forcerange="-20 20"/>
  </actuator>
</mujoco>
