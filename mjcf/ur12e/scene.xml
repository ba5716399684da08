<!-- The UR12e alone on a floor, for viewing: python -m mujoco.viewer --mjcf mjcf/ur12e/scene.xml -->
<mujoco model="ur12e scene">
  <include file="ur12e.xml"/>
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.05" rgba="0.8 0.8 0.8 1"/>
  </worldbody>
</mujoco>
