<!-- Small static scene for tests/test_render.py: a finite floor plane whose
     colour comes from its material (geom rgba left at the default), primitives
     of distinct colours, two fixed cameras with known fovy, one directional
     light. No collisions (contype/conaffinity 0), so mjx.put_model accepts it. -->
<mujoco model="render_test">
  <compiler angle="degree"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <asset>
    <!-- mjx.ray needs at least one material (MJX-NOTES.md). -->
    <material name="floor_mat" rgba="0.6 0.6 0.6 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 3" dir="0.3 0.3 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="1.2 1.2 0.1" material="floor_mat"/>
    <geom name="red_box" type="box" pos="0.35 0.2 0.1" size="0.1 0.1 0.1" rgba="1 0 0 1"/>
    <geom name="green_box" type="box" pos="-0.25 0.35 0.075" euler="0 0 30" size="0.075 0.075 0.075" rgba="0 1 0 1"/>
    <geom name="blue_sphere" type="sphere" pos="-0.2 -0.3 0.1" size="0.1" rgba="0 0 1 1"/>
    <geom name="yellow_capsule" type="capsule" fromto="0.35 -0.45 0.05 0.35 -0.15 0.05" size="0.05" rgba="1 1 0 1"/>
    <geom name="magenta_ellipsoid" type="ellipsoid" pos="0.1 0.55 0.08" size="0.12 0.06 0.08" rgba="1 0 1 1"/>
    <geom name="cyan_cylinder" type="cylinder" pos="-0.5 0 0.1" size="0.06 0.1" rgba="0 1 1 1"/>
    <!-- Hovering slab that casts a shadow on the floor. -->
    <geom name="white_slab" type="box" pos="-0.1 -0.1 0.45" size="0.12 0.12 0.02" rgba="1 1 1 1"/>
    <camera name="front" pos="1.2 0 0.7" xyaxes="0 1 0 -0.6 0 1.2" fovy="60"/>
    <camera name="side" pos="0 -1.5 1.2" xyaxes="1 0 0 0 1.2 1.5" fovy="45"/>
  </worldbody>
</mujoco>
