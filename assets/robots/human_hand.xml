<!--
  A right adult human hand floating in space, primitive geoms only, with the 21 MediaPipe hand
  landmarks as sites kp00 ... kp20 (0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP, PIP,
  DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky).

  Dimensions: adult (about 50th-percentile male) hand, length 0.19 m wrist crease to middle tip,
  breadth 0.085 m; metacarpophalangeal joints 0.082-0.096 m from the wrist; phalanx lengths
  (proximal/middle/distal) index 40/24/21 mm, middle 45/28/22, ring 42/27/21, pinky 33/20/19;
  thumb metacarpal/proximal/distal 46/32/28 mm (standard anthropometric tables, e.g. Buryanov &
  Kotiuk 2010; Garrett 1971). Ranges of motion from clinical norms (MCP flexion 90 deg,
  PIP 100 deg, DIP 80 deg, MCP abduction +-20 deg).

  Hand frame (the `wrist` body, origin kp00): x from the wrist towards the fingers, y towards the
  thumb (radial), z out of the back of the hand (dorsal); at zero the palm faces -z.
  The wrist pose is 3 slides (x, y, z) then 3 hinges (about x, then y, then z), each on its own
  body so that every body carries at most one joint; position actuators drive all 26 joints.
  Joints: thumb_cmc_abd, thumb_cmc_flex, thumb_mcp, thumb_ip; <finger>_mcp_abd, <finger>_mcp_flex,
  <finger>_pip, <finger>_dip for index, middle, ring, pinky (flexion positive).

  Sites: kp00 also carries the manipulator frame (z along the fingers, the approach direction;
  x out of the palm, the closing direction); `p1` marks the rest-pose point between the thumb and
  index tips (visualisation only: the human p1 is computed from kp04 and kp08).
  Only the palm and the distal phalanges collide (contype=2 conaffinity=1). The hand is gravity
  compensated (gravcomp=1) so the wrist actuators only hold the pose.
-->
<mujoco model="human_hand">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="skin" rgba="0.87 0.68 0.56 1" specular="0.2" shininess="0.2"/>
    <material name="skin_dark" rgba="0.8 0.6 0.5 1" specular="0.2" shininess="0.2"/>
  </asset>

  <default>
    <default class="human_hand">
      <joint type="hinge" limited="true" armature="0.001" damping="0.07"/>
      <geom contype="0" conaffinity="0" group="0" material="skin" rgba="0.87 0.68 0.56 1"/>
      <site group="4" size="0.005" rgba="0.1 0.3 1 1"/>
      <position ctrllimited="true" forcelimited="true"/>
      <default class="wrist_slide">
        <joint type="slide" armature="0.05" damping="60"/>
      </default>
      <default class="wrist_hinge">
        <joint armature="0.01" damping="1.5"/>
      </default>
      <!-- pads: condim 3 (sliding friction; torsional friction not needed: issue 19) -->
      <default class="skin_pad">
        <geom contype="2" conaffinity="1" condim="3" friction="1.5 0.01 0.001"
              solref="0.01 1" solimp="0.95 0.99 0.001" material="skin_dark" rgba="0.8 0.6 0.5 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="hand_root" childclass="human_hand">
      <site name="base" pos="0 0 0"/>
      <body name="hand_x" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hand_tx" class="wrist_slide" axis="1 0 0" range="-1.5 1.5"/>
        <body name="hand_y" gravcomp="1">
          <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
          <joint name="hand_ty" class="wrist_slide" axis="0 1 0" range="-1.5 1.5"/>
          <body name="hand_z" gravcomp="1">
            <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
            <joint name="hand_tz" class="wrist_slide" axis="0 0 1" range="-1.5 1.5"/>
            <body name="hand_rx_link" gravcomp="1">
              <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
              <joint name="hand_rx" class="wrist_hinge" axis="1 0 0" range="-3.1416 3.1416"/>
              <body name="hand_ry_link" gravcomp="1">
                <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                <joint name="hand_ry" class="wrist_hinge" axis="0 1 0" range="-3.1416 3.1416"/>
                <body name="wrist" gravcomp="1">
                  <joint name="hand_rz" class="wrist_hinge" axis="0 0 1" range="-3.1416 3.1416"/>
                  <site name="kp00" pos="0 0 0" xyaxes="0 0 -1 0 1 0"/>
                  <site name="p1" pos="0.14 0.0596 -0.0248" rgba="0 1 0 1"/>
                  <geom name="wrist_geom" type="capsule" fromto="-0.02 -0.022 0 -0.02 0.022 0" size="0.022" mass="0.05"/>
                  <geom name="palm_pad" class="skin_pad" type="box" pos="0.048 -0.004 0" size="0.046 0.041 0.013" mass="0.25"/>

                  <body name="thumb_cmc_link" pos="0.026 0.022 -0.012" quat="0.86652 -0.32258 0.06508 0.3753" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                    <joint name="thumb_cmc_abd" axis="0 0 1" range="-0.6 0.9"/>
                    <site name="kp01" pos="0 0 0"/>
                    <body name="thumb_metacarpal" gravcomp="1">
                      <joint name="thumb_cmc_flex" axis="0 1 0" range="-0.6 1.0"/>
                      <geom name="thumb_metacarpal_geom" type="capsule" fromto="0 0 0 0.046 0 0" size="0.013" mass="0.03"/>
                      <body name="thumb_proximal" pos="0.046 0 0" gravcomp="1">
                        <joint name="thumb_mcp" axis="0 1 0" range="-0.3 1.1"/>
                        <site name="kp02" pos="0 0 0"/>
                        <geom name="thumb_proximal_geom" type="capsule" fromto="0 0 0 0.032 0 0" size="0.0105" mass="0.012"/>
                        <body name="thumb_distal" pos="0.032 0 0" gravcomp="1">
                          <joint name="thumb_ip" axis="0 1 0" range="-0.3 1.4"/>
                          <site name="kp03" pos="0 0 0"/>
                          <geom name="thumb_distal_pad" class="skin_pad" type="capsule" fromto="0 0 0 0.0185 0 0" size="0.0095" mass="0.007"/>
                          <site name="kp04" pos="0.028 0 0"/>
                        </body>
                      </body>
                    </body>
                  </body>
                  <body name="index_mcp_link" pos="0.094 0.026 0" quat="0.9992 0 0 0.03999" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                    <joint name="index_mcp_abd" axis="0 0 1" range="-0.35 0.35"/>
                    <site name="kp05" pos="0 0 0"/>
                    <body name="index_proximal" gravcomp="1">
                      <joint name="index_mcp_flex" axis="0 1 0" range="-0.35 1.57"/>
                      <geom name="index_proximal_geom" type="capsule" fromto="0 0 0 0.04 0 0" size="0.01" mass="0.012"/>
                      <body name="index_middle" pos="0.04 0 0" gravcomp="1">
                        <joint name="index_pip" axis="0 1 0" range="0 1.75"/>
                        <site name="kp06" pos="0 0 0"/>
                        <geom name="index_middle_geom" type="capsule" fromto="0 0 0 0.024 0 0" size="0.0092" mass="0.007"/>
                        <body name="index_distal" pos="0.024 0 0" gravcomp="1">
                          <joint name="index_dip" axis="0 1 0" range="0 1.4"/>
                          <site name="kp07" pos="0 0 0"/>
                          <geom name="index_distal_pad" class="skin_pad" type="capsule" fromto="0 0 0 0.0125 0 0" size="0.0085" mass="0.005"/>
                          <site name="kp08" pos="0.021 0 0"/>
                        </body>
                      </body>
                    </body>
                  </body>
                  <body name="middle_mcp_link" pos="0.096 0.004 0" quat="1 0 0 0" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                    <joint name="middle_mcp_abd" axis="0 0 1" range="-0.35 0.35"/>
                    <site name="kp09" pos="0 0 0"/>
                    <body name="middle_proximal" gravcomp="1">
                      <joint name="middle_mcp_flex" axis="0 1 0" range="-0.35 1.57"/>
                      <geom name="middle_proximal_geom" type="capsule" fromto="0 0 0 0.045 0 0" size="0.0105" mass="0.012"/>
                      <body name="middle_middle" pos="0.045 0 0" gravcomp="1">
                        <joint name="middle_pip" axis="0 1 0" range="0 1.75"/>
                        <site name="kp10" pos="0 0 0"/>
                        <geom name="middle_middle_geom" type="capsule" fromto="0 0 0 0.028 0 0" size="0.00966" mass="0.007"/>
                        <body name="middle_distal" pos="0.028 0 0" gravcomp="1">
                          <joint name="middle_dip" axis="0 1 0" range="0 1.4"/>
                          <site name="kp11" pos="0 0 0"/>
                          <geom name="middle_distal_pad" class="skin_pad" type="capsule" fromto="0 0 0 0.01307 0 0" size="0.00893" mass="0.005"/>
                          <site name="kp12" pos="0.022 0 0"/>
                        </body>
                      </body>
                    </body>
                  </body>
                  <body name="ring_mcp_link" pos="0.09 -0.016 0" quat="0.9992 0 0 -0.03999" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                    <joint name="ring_mcp_abd" axis="0 0 1" range="-0.35 0.35"/>
                    <site name="kp13" pos="0 0 0"/>
                    <body name="ring_proximal" gravcomp="1">
                      <joint name="ring_mcp_flex" axis="0 1 0" range="-0.35 1.57"/>
                      <geom name="ring_proximal_geom" type="capsule" fromto="0 0 0 0.042 0 0" size="0.01" mass="0.012"/>
                      <body name="ring_middle" pos="0.042 0 0" gravcomp="1">
                        <joint name="ring_pip" axis="0 1 0" range="0 1.75"/>
                        <site name="kp14" pos="0 0 0"/>
                        <geom name="ring_middle_geom" type="capsule" fromto="0 0 0 0.027 0 0" size="0.0092" mass="0.007"/>
                        <body name="ring_distal" pos="0.027 0 0" gravcomp="1">
                          <joint name="ring_dip" axis="0 1 0" range="0 1.4"/>
                          <site name="kp15" pos="0 0 0"/>
                          <geom name="ring_distal_pad" class="skin_pad" type="capsule" fromto="0 0 0 0.0125 0 0" size="0.0085" mass="0.005"/>
                          <site name="kp16" pos="0.021 0 0"/>
                        </body>
                      </body>
                    </body>
                  </body>
                  <body name="pinky_mcp_link" pos="0.082 -0.036 0" quat="0.99595 0 0 -0.08988" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
                    <joint name="pinky_mcp_abd" axis="0 0 1" range="-0.35 0.35"/>
                    <site name="kp17" pos="0 0 0"/>
                    <body name="pinky_proximal" gravcomp="1">
                      <joint name="pinky_mcp_flex" axis="0 1 0" range="-0.35 1.57"/>
                      <geom name="pinky_proximal_geom" type="capsule" fromto="0 0 0 0.033 0 0" size="0.009" mass="0.012"/>
                      <body name="pinky_middle" pos="0.033 0 0" gravcomp="1">
                        <joint name="pinky_pip" axis="0 1 0" range="0 1.75"/>
                        <site name="kp18" pos="0 0 0"/>
                        <geom name="pinky_middle_geom" type="capsule" fromto="0 0 0 0.02 0 0" size="0.00828" mass="0.007"/>
                        <body name="pinky_distal" pos="0.02 0 0" gravcomp="1">
                          <joint name="pinky_dip" axis="0 1 0" range="0 1.4"/>
                          <site name="kp19" pos="0 0 0"/>
                          <geom name="pinky_distal_pad" class="skin_pad" type="capsule" fromto="0 0 0 0.01135 0 0" size="0.00765" mass="0.005"/>
                          <site name="kp20" pos="0.019 0 0"/>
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

  <actuator>
    <position name="hand_tx" joint="hand_tx" kp="2000" ctrlrange="-1.5 1.5" forcerange="-100 100"/>
    <position name="hand_ty" joint="hand_ty" kp="2000" ctrlrange="-1.5 1.5" forcerange="-100 100"/>
    <position name="hand_tz" joint="hand_tz" kp="2000" ctrlrange="-1.5 1.5" forcerange="-100 100"/>
    <position name="hand_rx" joint="hand_rx" kp="50" ctrlrange="-3.1416 3.1416" forcerange="-20 20"/>
    <position name="hand_ry" joint="hand_ry" kp="50" ctrlrange="-3.1416 3.1416" forcerange="-20 20"/>
    <position name="hand_rz" joint="hand_rz" kp="50" ctrlrange="-3.1416 3.1416" forcerange="-20 20"/>
    <position name="thumb_cmc_abd" joint="thumb_cmc_abd" kp="1" ctrlrange="-0.6 0.9" forcerange="-1 1"/>
    <position name="thumb_cmc_flex" joint="thumb_cmc_flex" kp="1" ctrlrange="-0.6 1.0" forcerange="-1 1"/>
    <position name="thumb_mcp" joint="thumb_mcp" kp="1" ctrlrange="-0.3 1.1" forcerange="-1 1"/>
    <position name="thumb_ip" joint="thumb_ip" kp="1" ctrlrange="-0.3 1.4" forcerange="-1 1"/>
    <position name="index_mcp_abd" joint="index_mcp_abd" kp="1" ctrlrange="-0.35 0.35" forcerange="-1 1"/>
    <position name="index_mcp_flex" joint="index_mcp_flex" kp="1" ctrlrange="-0.35 1.57" forcerange="-1 1"/>
    <position name="index_pip" joint="index_pip" kp="1" ctrlrange="0 1.75" forcerange="-1 1"/>
    <position name="index_dip" joint="index_dip" kp="1" ctrlrange="0 1.4" forcerange="-1 1"/>
    <position name="middle_mcp_abd" joint="middle_mcp_abd" kp="1" ctrlrange="-0.35 0.35" forcerange="-1 1"/>
    <position name="middle_mcp_flex" joint="middle_mcp_flex" kp="1" ctrlrange="-0.35 1.57" forcerange="-1 1"/>
    <position name="middle_pip" joint="middle_pip" kp="1" ctrlrange="0 1.75" forcerange="-1 1"/>
    <position name="middle_dip" joint="middle_dip" kp="1" ctrlrange="0 1.4" forcerange="-1 1"/>
    <position name="ring_mcp_abd" joint="ring_mcp_abd" kp="1" ctrlrange="-0.35 0.35" forcerange="-1 1"/>
    <position name="ring_mcp_flex" joint="ring_mcp_flex" kp="1" ctrlrange="-0.35 1.57" forcerange="-1 1"/>
    <position name="ring_pip" joint="ring_pip" kp="1" ctrlrange="0 1.75" forcerange="-1 1"/>
    <position name="ring_dip" joint="ring_dip" kp="1" ctrlrange="0 1.4" forcerange="-1 1"/>
    <position name="pinky_mcp_abd" joint="pinky_mcp_abd" kp="1" ctrlrange="-0.35 0.35" forcerange="-1 1"/>
    <position name="pinky_mcp_flex" joint="pinky_mcp_flex" kp="1" ctrlrange="-0.35 1.57" forcerange="-1 1"/>
    <position name="pinky_pip" joint="pinky_pip" kp="1" ctrlrange="0 1.75" forcerange="-1 1"/>
    <position name="pinky_dip" joint="pinky_dip" kp="1" ctrlrange="0 1.4" forcerange="-1 1"/>
  </actuator>
</mujoco>
