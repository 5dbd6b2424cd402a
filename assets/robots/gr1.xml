<!--
  Fourier GR-1 (GR1T1) humanoid upper body with two 6-DoF dexterous hands, primitive geoms only.

  Kinematics and joint limits from Fourier's GR1T1 description as shipped with robosuite/RoboCasa
  (robosuite/models/assets/robots/gr1/robot.xml): pelvis->waist yaw 0.0065 m, ->waist pitch
  0.055 m, ->waist roll (torso) 0.085 m; shoulders at (0, +-0.12664, 0.21725) m on the torso,
  tilted 25 deg about x; shoulder pitch->roll 0.067 m, roll->yaw (0, +-0.04, -0.0575) m, upper
  arm 0.18853 m, elbow->wrist yaw 0.0405 m, forearm 0.20154 m to the wrist roll/pitch centre.
  Joint axes and ranges per side follow that file (tiny off-axis terms dropped). The head's three
  joints are fixed here; `head_cam` sits on the head, on the torso, so it moves with the waist
  (it looks forward, 30 deg down, as robosuite's `robotview`).
  Hands follow the Fourier 6-DoF hand layout (robosuite fourier_*_hand.xml): thumb yaw + thumb
  pitch, index/middle/ring/pinky proximal flexion, each with a coupled distal joint (<equality>,
  intermediate = 1.1 x proximal, thumb distal = thumb pitch); fingers 0.032 m + 0.040-0.049 m,
  knuckles 0.097-0.100 m from the wrist. Thumb yaw swings the thumb from the palm plane into
  opposition in front of the palm; thumb pitch then flexes it towards the palm and the index/middle
  pads (axis tilted 30 deg), so an object between thumb and fingers is squeezed from both sides.

  Conventions
  - `base` site: pelvis origin (fixed; scenes put the pelvis at standing height). Waist yaw,
    pitch, roll in that order; both arms hang from the torso (waist roll link).
  - At the zero pose the arms hang down, palms face the body (medial), thumbs point forward (+x).
  - `<side>_p0`: wrist centre (wrist roll/pitch axes); `<side>_p1`: palm grasp centre, 0.125 m
    from the wrist and 0.024 m off the palm surface, where thumb and fingers close on an object.
    Frame: z along the fingers (approach), x along the palm normal (the finger closing direction).
  - Only the palm and the finger/thumb tips collide (contype=2 conaffinity=1): with objects and
    the table, never with each other. Everything is gravity compensated (gravcomp=1).
  - Names use '_' (not '/'), because dm_control.mjcf reserves '/' for scoping.
-->
<mujoco model="gr1">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="gr1_white" rgba="0.88 0.88 0.9 1" specular="0.3" shininess="0.3"/>
    <material name="gr1_dark" rgba="0.2 0.2 0.22 1" specular="0.3" shininess="0.3"/>
    <material name="gr1_hand" rgba="0.12 0.12 0.12 1"/>
    <material name="gr1_visor" rgba="0.05 0.05 0.08 1" specular="0.8" shininess="0.8"/>
  </asset>

  <default>
    <default class="gr1">
      <joint type="hinge" limited="true" armature="0.1" damping="5"/>
      <geom contype="0" conaffinity="0" group="0" material="gr1_white" rgba="0.88 0.88 0.9 1"/>
      <site group="4" size="0.008" rgba="1 0 0 1"/>
      <position ctrllimited="true" forcelimited="true"/>
      <equality solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <default class="gr1_dark">
        <geom material="gr1_dark" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="gr1_waist">
        <joint armature="0.5" damping="60"/>
      </default>
      <default class="gr1_shoulder">
        <joint armature="0.2" damping="15"/>
      </default>
      <default class="gr1_upper">
        <joint armature="0.1" damping="8"/>
      </default>
      <default class="gr1_elbow">
        <joint armature="0.2" damping="10"/>
      </default>
      <default class="gr1_wrist">
        <joint armature="0.05" damping="3"/>
      </default>
      <default class="gr1_finger">
        <joint armature="0.002" damping="0.15"/>
        <geom material="gr1_hand" rgba="0.12 0.12 0.12 1"/>
      </default>
      <!-- pads: condim 4 (torsional friction): with 3, tray_to_plate 179/200 against 192 (issue 19) -->
      <default class="gr1_pad">
        <geom contype="2" conaffinity="1" condim="4" friction="1.5 0.01 0.001"
              solref="0.01 1" solimp="0.95 0.99 0.001" material="gr1_hand" rgba="0.12 0.12 0.12 1"/>
      </default>
      <default class="gr1_couple">
        <equality solref="0.01 1" solimp="0.95 0.99 0.001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" childclass="gr1">
      <site name="base" pos="0 0 0"/>
      <geom name="pelvis_geom" type="box" pos="-0.03 0 -0.04" size="0.08 0.12 0.06" class="gr1_dark" mass="6.45"/>
      <body name="waist_yaw_link" pos="0 0 0.0065" gravcomp="1">
        <joint name="waist_yaw" axis="0 0 1" range="-1.05 1.05" class="gr1_waist"/>
        <geom name="waist_yaw_geom" type="capsule" fromto="0 0 0 0 0 0.05" size="0.05" class="gr1_dark" mass="0.38"/>
        <body name="waist_pitch_link" pos="0 0 0.055" gravcomp="1">
          <joint name="waist_pitch" axis="0 1 0" range="-0.52 1.22" class="gr1_waist"/>
          <geom name="waist_pitch_geom" type="capsule" fromto="0 -0.05 0.04 0 0.05 0.04" size="0.05" class="gr1_dark" mass="4.4"/>
          <body name="torso_link" pos="0 0 0.085" gravcomp="1">
            <joint name="waist_roll" axis="1 0 0" range="-0.7 0.7" class="gr1_waist"/>
            <geom name="torso_geom" type="box" pos="-0.01 0 0.16" size="0.08 0.11 0.13" mass="7.34"/>
            <geom name="neck_geom" type="capsule" fromto="0 0 0.28 0 0 0.34" size="0.03" class="gr1_dark" mass="0.2"/>
            <body name="head_link" pos="0.001 0 0.331" gravcomp="1">
              <geom name="head_geom" type="sphere" pos="0 0 0.085" size="0.085" mass="0.5"/>
              <geom name="head_visor" type="box" pos="0.06 0 0.1" size="0.02 0.06 0.025" material="gr1_visor" rgba="0.05 0.05 0.08 1" mass="0.01"/>
              <camera name="head_cam" pos="0.09 0 0.1" xyaxes="0 -1 0 0.5 0 0.866" fovy="60"/>
            </body>

            <!-- left arm (7 DoF) and 6-DoF hand -->
            <body name="left_arm_mount" pos="0 0.12664 0.21725" quat="0.976296 0.21644 0 0">
              <body name="left_upper_arm_pitch_link" gravcomp="1">
                <joint name="left_shoulder_pitch" axis="0 -1 0" range="-1.0472 2.618" class="gr1_shoulder"/>
                <geom name="left_shoulder_geom" type="capsule" fromto="0 0 0 0 0.06 0" size="0.045" class="gr1_dark" mass="0.78"/>
                <body name="left_upper_arm_roll_link" pos="0 0.067 0" quat="0.976296 -0.21644 0 0" gravcomp="1">
                  <joint name="left_shoulder_roll" axis="-1 0 0" range="-2.618 0" class="gr1_shoulder"/>
                  <geom name="left_shoulder_roll_geom" type="capsule" fromto="0 0 0 0 0.04 -0.0575" size="0.035" class="gr1_dark" mass="0.08"/>
                  <body name="left_upper_arm_yaw_link" pos="0 0.04 -0.0575" gravcomp="1">
                    <joint name="left_shoulder_yaw" axis="0 0 1" range="-1.5708 1.5708" class="gr1_upper"/>
                    <geom name="left_upper_arm_geom" type="capsule" fromto="0 0 0 0 0 -0.17" size="0.04" mass="0.79"/>
                    <body name="left_lower_arm_pitch_link" pos="0 0 -0.18853" gravcomp="1">
                      <joint name="left_elbow_pitch" axis="0 -1 0" range="0 1.5708" class="gr1_elbow"/>
                      <geom name="left_elbow_geom" type="capsule" fromto="0 -0.025 0 0 0.025 0" size="0.035" class="gr1_dark" mass="0.06"/>
                      <body name="left_hand_yaw_link" pos="0 0 -0.0405" gravcomp="1">
                        <joint name="left_wrist_yaw" axis="0 0 1" range="-1.5708 1.5708" class="gr1_wrist"/>
                        <geom name="left_forearm_geom" type="capsule" fromto="0 0 0 0 0 -0.18" size="0.035" mass="0.61"/>
                        <body name="left_hand_roll_link" pos="0 0 -0.20154" gravcomp="1">
                          <joint name="left_wrist_roll" axis="-1 0 0" range="-0.3665 0.3665" class="gr1_wrist"/>
                          <geom name="left_wrist_geom" type="sphere" size="0.022" class="gr1_dark" mass="0.01"/>
                          <body name="left_hand_pitch_link" gravcomp="1">
                            <joint name="left_wrist_pitch" axis="0 1 0" range="-0.3665 0.3665" class="gr1_wrist"/>
                            <site name="left_p0" pos="0 0 0" xyaxes="0 -1 0 -1 0 0"/>
                            <site name="left_p1" pos="0.02 -0.04 -0.125" xyaxes="0 -1 0 -1 0 0" rgba="0 1 0 1"/>
                            <geom name="left_palm_pad" class="gr1_pad" type="box" pos="0 0 -0.055" size="0.042 0.016 0.048" mass="0.35"/>
                            <body name="left_thumb_base_link" pos="0.022 -0.012 -0.025" gravcomp="1">
                              <joint name="left_thumb_yaw" class="gr1_finger" axis="0 0 -1" range="0 1.74"/>
                              <geom name="left_thumb_base_geom" type="sphere" size="0.012" mass="0.02"/>
                              <body name="left_thumb_proximal_link" pos="0.009 0 -0.012" gravcomp="1">
                                <joint name="left_thumb_pitch" class="gr1_finger" axis="-0.4 0.866 -0.3" range="0 1.22"/>
                                <geom name="left_thumb_proximal_geom" type="capsule" fromto="0 0 0 0.03 0 -0.04" size="0.0095" mass="0.02"/>
                                <body name="left_thumb_distal_link" pos="0.03 0 -0.04" gravcomp="1">
                                  <joint name="left_thumb_distal" class="gr1_finger" axis="-0.4 0.866 -0.3" range="0 1.23"/>
                                  <geom name="left_thumb_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0.0198 0 -0.0264" size="0.0085" mass="0.012"/>
                                  <site name="left_thumb_tip" pos="0.0249 0 -0.0332"/>
                                </body>
                              </body>
                            </body>
                            <body name="left_index_proximal_link" pos="0.027 -0.006 -0.098" gravcomp="1">
                              <joint name="left_index_proximal" class="gr1_finger" axis="-1 0 0" range="0 1.57"/>
                              <geom name="left_index_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="left_index_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="left_index_intermediate" class="gr1_finger" axis="-1 0 0" range="0 1.74"/>
                                <geom name="left_index_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.038" size="0.008" mass="0.012"/>
                                <site name="left_index_tip" pos="0 0 -0.046"/>
                              </body>
                            </body>
                            <body name="left_middle_proximal_link" pos="0.009 -0.006 -0.1" gravcomp="1">
                              <joint name="left_middle_proximal" class="gr1_finger" axis="-1 0 0" range="0 1.57"/>
                              <geom name="left_middle_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="left_middle_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="left_middle_intermediate" class="gr1_finger" axis="-1 0 0" range="0 1.74"/>
                                <geom name="left_middle_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.041" size="0.008" mass="0.012"/>
                                <site name="left_middle_tip" pos="0 0 -0.049"/>
                              </body>
                            </body>
                            <body name="left_ring_proximal_link" pos="-0.01 -0.006 -0.099" gravcomp="1">
                              <joint name="left_ring_proximal" class="gr1_finger" axis="-1 0 0" range="0 1.57"/>
                              <geom name="left_ring_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="left_ring_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="left_ring_intermediate" class="gr1_finger" axis="-1 0 0" range="0 1.74"/>
                                <geom name="left_ring_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.038" size="0.008" mass="0.012"/>
                                <site name="left_ring_tip" pos="0 0 -0.046"/>
                              </body>
                            </body>
                            <body name="left_pinky_proximal_link" pos="-0.028 -0.006 -0.097" gravcomp="1">
                              <joint name="left_pinky_proximal" class="gr1_finger" axis="-1 0 0" range="0 1.57"/>
                              <geom name="left_pinky_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="left_pinky_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="left_pinky_intermediate" class="gr1_finger" axis="-1 0 0" range="0 1.74"/>
                                <geom name="left_pinky_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.008" mass="0.012"/>
                                <site name="left_pinky_tip" pos="0 0 -0.04"/>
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
            <!-- right arm (7 DoF) and 6-DoF hand -->
            <body name="right_arm_mount" pos="0 -0.12664 0.21725" quat="0.976296 -0.21644 0 0">
              <body name="right_upper_arm_pitch_link" gravcomp="1">
                <joint name="right_shoulder_pitch" axis="0 1 0" range="-2.618 1.0472" class="gr1_shoulder"/>
                <geom name="right_shoulder_geom" type="capsule" fromto="0 0 0 0 -0.06 0" size="0.045" class="gr1_dark" mass="0.78"/>
                <body name="right_upper_arm_roll_link" pos="0 -0.067 0" quat="0.976296 0.21644 0 0" gravcomp="1">
                  <joint name="right_shoulder_roll" axis="-1 0 0" range="0 2.618" class="gr1_shoulder"/>
                  <geom name="right_shoulder_roll_geom" type="capsule" fromto="0 0 0 0 -0.04 -0.0575" size="0.035" class="gr1_dark" mass="0.08"/>
                  <body name="right_upper_arm_yaw_link" pos="0 -0.04 -0.0575" gravcomp="1">
                    <joint name="right_shoulder_yaw" axis="0 0 1" range="-1.5708 1.5708" class="gr1_upper"/>
                    <geom name="right_upper_arm_geom" type="capsule" fromto="0 0 0 0 0 -0.17" size="0.04" mass="0.79"/>
                    <body name="right_lower_arm_pitch_link" pos="0 0 -0.18853" gravcomp="1">
                      <joint name="right_elbow_pitch" axis="0 1 0" range="-1.5708 0" class="gr1_elbow"/>
                      <geom name="right_elbow_geom" type="capsule" fromto="0 -0.025 0 0 0.025 0" size="0.035" class="gr1_dark" mass="0.06"/>
                      <body name="right_hand_yaw_link" pos="0 0 -0.0405" gravcomp="1">
                        <joint name="right_wrist_yaw" axis="0 0 1" range="-1.5708 1.5708" class="gr1_wrist"/>
                        <geom name="right_forearm_geom" type="capsule" fromto="0 0 0 0 0 -0.18" size="0.035" mass="0.61"/>
                        <body name="right_hand_roll_link" pos="0 0 -0.20154" gravcomp="1">
                          <joint name="right_wrist_roll" axis="1 0 0" range="-0.3665 0.3665" class="gr1_wrist"/>
                          <geom name="right_wrist_geom" type="sphere" size="0.022" class="gr1_dark" mass="0.01"/>
                          <body name="right_hand_pitch_link" gravcomp="1">
                            <joint name="right_wrist_pitch" axis="0 1 0" range="-0.3665 0.3665" class="gr1_wrist"/>
                            <site name="right_p0" pos="0 0 0" xyaxes="0 1 0 1 0 0"/>
                            <site name="right_p1" pos="0.02 0.04 -0.125" xyaxes="0 1 0 1 0 0" rgba="0 1 0 1"/>
                            <geom name="right_palm_pad" class="gr1_pad" type="box" pos="0 0 -0.055" size="0.042 0.016 0.048" mass="0.35"/>
                            <body name="right_thumb_base_link" pos="0.022 0.012 -0.025" gravcomp="1">
                              <joint name="right_thumb_yaw" class="gr1_finger" axis="0 0 1" range="0 1.74"/>
                              <geom name="right_thumb_base_geom" type="sphere" size="0.012" mass="0.02"/>
                              <body name="right_thumb_proximal_link" pos="0.009 0 -0.012" gravcomp="1">
                                <joint name="right_thumb_pitch" class="gr1_finger" axis="0.4 0.866 0.3" range="0 1.22"/>
                                <geom name="right_thumb_proximal_geom" type="capsule" fromto="0 0 0 0.03 0 -0.04" size="0.0095" mass="0.02"/>
                                <body name="right_thumb_distal_link" pos="0.03 0 -0.04" gravcomp="1">
                                  <joint name="right_thumb_distal" class="gr1_finger" axis="0.4 0.866 0.3" range="0 1.23"/>
                                  <geom name="right_thumb_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0.0198 0 -0.0264" size="0.0085" mass="0.012"/>
                                  <site name="right_thumb_tip" pos="0.0249 0 -0.0332"/>
                                </body>
                              </body>
                            </body>
                            <body name="right_index_proximal_link" pos="0.027 0.006 -0.098" gravcomp="1">
                              <joint name="right_index_proximal" class="gr1_finger" axis="1 0 0" range="0 1.57"/>
                              <geom name="right_index_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="right_index_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="right_index_intermediate" class="gr1_finger" axis="1 0 0" range="0 1.74"/>
                                <geom name="right_index_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.038" size="0.008" mass="0.012"/>
                                <site name="right_index_tip" pos="0 0 -0.046"/>
                              </body>
                            </body>
                            <body name="right_middle_proximal_link" pos="0.009 0.006 -0.1" gravcomp="1">
                              <joint name="right_middle_proximal" class="gr1_finger" axis="1 0 0" range="0 1.57"/>
                              <geom name="right_middle_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="right_middle_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="right_middle_intermediate" class="gr1_finger" axis="1 0 0" range="0 1.74"/>
                                <geom name="right_middle_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.041" size="0.008" mass="0.012"/>
                                <site name="right_middle_tip" pos="0 0 -0.049"/>
                              </body>
                            </body>
                            <body name="right_ring_proximal_link" pos="-0.01 0.006 -0.099" gravcomp="1">
                              <joint name="right_ring_proximal" class="gr1_finger" axis="1 0 0" range="0 1.57"/>
                              <geom name="right_ring_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="right_ring_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="right_ring_intermediate" class="gr1_finger" axis="1 0 0" range="0 1.74"/>
                                <geom name="right_ring_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.038" size="0.008" mass="0.012"/>
                                <site name="right_ring_tip" pos="0 0 -0.046"/>
                              </body>
                            </body>
                            <body name="right_pinky_proximal_link" pos="-0.028 0.006 -0.097" gravcomp="1">
                              <joint name="right_pinky_proximal" class="gr1_finger" axis="1 0 0" range="0 1.57"/>
                              <geom name="right_pinky_proximal_geom" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.0085" mass="0.015"/>
                              <body name="right_pinky_intermediate_link" pos="0 0 -0.032" gravcomp="1">
                                <joint name="right_pinky_intermediate" class="gr1_finger" axis="1 0 0" range="0 1.74"/>
                                <geom name="right_pinky_tip_pad" class="gr1_pad" type="capsule" fromto="0 0 0 0 0 -0.032" size="0.008" mass="0.012"/>
                                <site name="right_pinky_tip" pos="0 0 -0.04"/>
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
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="left_thumb_coupling" joint1="left_thumb_distal" joint2="left_thumb_pitch" polycoef="0 1 0 0 0" class="gr1_couple"/>
    <joint name="left_index_coupling" joint1="left_index_intermediate" joint2="left_index_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="left_middle_coupling" joint1="left_middle_intermediate" joint2="left_middle_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="left_ring_coupling" joint1="left_ring_intermediate" joint2="left_ring_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="left_pinky_coupling" joint1="left_pinky_intermediate" joint2="left_pinky_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="right_thumb_coupling" joint1="right_thumb_distal" joint2="right_thumb_pitch" polycoef="0 1 0 0 0" class="gr1_couple"/>
    <joint name="right_index_coupling" joint1="right_index_intermediate" joint2="right_index_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="right_middle_coupling" joint1="right_middle_intermediate" joint2="right_middle_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="right_ring_coupling" joint1="right_ring_intermediate" joint2="right_ring_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
    <joint name="right_pinky_coupling" joint1="right_pinky_intermediate" joint2="right_pinky_proximal" polycoef="0 1.1 0 0 0" class="gr1_couple"/>
  </equality>

  <actuator>
    <position name="waist_yaw" joint="waist_yaw" kp="600" ctrlrange="-1.05 1.05" forcerange="-150 150"/>
    <position name="waist_pitch" joint="waist_pitch" kp="600" ctrlrange="-0.52 1.22" forcerange="-150 150"/>
    <position name="waist_roll" joint="waist_roll" kp="600" ctrlrange="-0.7 0.7" forcerange="-150 150"/>
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" kp="200" ctrlrange="-1.0472 2.618" forcerange="-60 60"/>
    <position name="left_shoulder_roll" joint="left_shoulder_roll" kp="200" ctrlrange="-2.618 0" forcerange="-60 60"/>
    <position name="left_shoulder_yaw" joint="left_shoulder_yaw" kp="150" ctrlrange="-1.5708 1.5708" forcerange="-40 40"/>
    <position name="left_elbow_pitch" joint="left_elbow_pitch" kp="150" ctrlrange="0 1.5708" forcerange="-40 40"/>
    <position name="left_wrist_yaw" joint="left_wrist_yaw" kp="40" ctrlrange="-1.5708 1.5708" forcerange="-15 15"/>
    <position name="left_wrist_roll" joint="left_wrist_roll" kp="40" ctrlrange="-0.3665 0.3665" forcerange="-15 15"/>
    <position name="left_wrist_pitch" joint="left_wrist_pitch" kp="40" ctrlrange="-0.3665 0.3665" forcerange="-15 15"/>
    <position name="left_thumb_yaw" joint="left_thumb_yaw" kp="3" ctrlrange="0 1.74" forcerange="-2 2"/>
    <position name="left_thumb_pitch" joint="left_thumb_pitch" kp="3" ctrlrange="0 1.22" forcerange="-2 2"/>
    <position name="left_index_proximal" joint="left_index_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="left_middle_proximal" joint="left_middle_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="left_ring_proximal" joint="left_ring_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="left_pinky_proximal" joint="left_pinky_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" kp="200" ctrlrange="-2.618 1.0472" forcerange="-60 60"/>
    <position name="right_shoulder_roll" joint="right_shoulder_roll" kp="200" ctrlrange="0 2.618" forcerange="-60 60"/>
    <position name="right_shoulder_yaw" joint="right_shoulder_yaw" kp="150" ctrlrange="-1.5708 1.5708" forcerange="-40 40"/>
    <position name="right_elbow_pitch" joint="right_elbow_pitch" kp="150" ctrlrange="-1.5708 0" forcerange="-40 40"/>
    <position name="right_wrist_yaw" joint="right_wrist_yaw" kp="40" ctrlrange="-1.5708 1.5708" forcerange="-15 15"/>
    <position name="right_wrist_roll" joint="right_wrist_roll" kp="40" ctrlrange="-0.3665 0.3665" forcerange="-15 15"/>
    <position name="right_wrist_pitch" joint="right_wrist_pitch" kp="40" ctrlrange="-0.3665 0.3665" forcerange="-15 15"/>
    <position name="right_thumb_yaw" joint="right_thumb_yaw" kp="3" ctrlrange="0 1.74" forcerange="-2 2"/>
    <position name="right_thumb_pitch" joint="right_thumb_pitch" kp="3" ctrlrange="0 1.22" forcerange="-2 2"/>
    <position name="right_index_proximal" joint="right_index_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="right_middle_proximal" joint="right_middle_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="right_ring_proximal" joint="right_ring_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
    <position name="right_pinky_proximal" joint="right_pinky_proximal" kp="3" ctrlrange="0 1.57" forcerange="-2 2"/>
  </actuator>
</mujoco>
