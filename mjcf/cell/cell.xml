<!-- The cell's static surroundings. The table and the two arm mounts are added by
     twin.scene from cell.yaml (the single source of those numbers). -->
<mujoco model="bicell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>
  <visual>
    <global offwidth="1280" offheight="960" azimuth="90" elevation="-25"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.92 0.94 0.97" rgb2="0.62 0.67 0.74"
             width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.76 0.78 0.80"
             width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="table" rgba="0.55 0.42 0.30 1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.5 -1.0 3.0" dir="-0.2 0.4 -1" directional="true" castshadow="true"/>
    <light name="fill" pos="-1.5 2.0 2.5" dir="0.5 -0.6 -1" directional="true" castshadow="false"
           diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 -0.75" material="floor"
          contype="0" conaffinity="0" group="2"/>
    <camera name="overview" pos="0 -1.45 1.5" xyaxes="1 0 0 0 0.524 0.851" fovy="50"/>
    <camera name="front" pos="0 2.3 1.1" xyaxes="-1 0 0 0 -0.42 0.91"/>
    <camera name="top" pos="0 0.45 2.6" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
