<!-- Parallel-jaw gripper with the size and 0-140 mm stroke of a Robotiq 2F-140, written for
     bicompodiff (see README.md). The root body frame is the grasp frame of docs/frames.md 3:
     origin at the gripper base (mounted on the UR tool0 flange), +z the approach direction,
     +x the closing direction. The TCP, centre between the pads, lies at z = 0.19 m.
     Collision geoms group 3, visual group 2, sites group 4. -->
<mujoco model="gripper_2f140">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <default>
    <default class="gripper">
      <site group="4" size="0.006"/>
      <default class="g_visual">
        <geom group="2" contype="0" conaffinity="0" density="0" rgba="0.15 0.15 0.17 1"/>
      </default>
      <default class="g_collision">
        <geom group="3" density="0" rgba="0.9 0.4 0.2 0.3" condim="3" friction="0.8 0.005 0.0001"/>
      </default>
      <!-- finger pads: the contact settings that held friction grasps (docs/libraries.md 5) -->
      <default class="pad">
        <geom type="box" size="0.004 0.01 0.02" group="3" density="0" priority="1"
              friction="1 0.005 0.0001" condim="4" solref="0.004 1"
              solimp="0.95 0.99 0.001 0.5 2" rgba="0.1 0.6 0.3 1"/>
      </default>
      <default class="finger_joint">
        <joint type="slide" range="0 0.07" damping="40" armature="0.02"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="gripper_base" gravcomp="1" childclass="gripper">
      <inertial pos="0 0 0.07" mass="0.8" diaginertia="0.0022 0.0016 0.0012"/>
      <site name="grasp" pos="0 0 0"/>
      <site name="tcp" pos="0 0 0.19"/>
      <geom class="g_visual" type="cylinder" fromto="0 0 0 0 0 0.03" size="0.04"/>
      <geom class="g_visual" type="box" pos="0 0 0.0775" size="0.075 0.035 0.0475"/>
      <geom name="coupling_col" class="g_collision" type="cylinder" fromto="0 0 0 0 0 0.03" size="0.04"/>
      <geom name="palm_col" class="g_collision" type="box" pos="0 0 0.0775" size="0.075 0.035 0.0475"/>
      <body name="finger_right" gravcomp="1">
        <joint name="finger_right_joint" class="finger_joint" axis="1 0 0"/>
        <inertial pos="0.016 0 0.17" mass="0.1" diaginertia="0.00008 0.00008 0.00002"/>
        <geom class="g_visual" type="box" pos="0.016 0 0.17" size="0.008 0.014 0.045" rgba="0.3 0.3 0.33 1"/>
        <geom name="finger_right_col" class="g_collision" type="box" pos="0.016 0 0.17" size="0.008 0.014 0.045"/>
        <geom name="pad_right" class="pad" pos="0.004 0 0.19"/>
      </body>
      <body name="finger_left" gravcomp="1">
        <joint name="finger_left_joint" class="finger_joint" axis="-1 0 0"/>
        <inertial pos="-0.016 0 0.17" mass="0.1" diaginertia="0.00008 0.00008 0.00002"/>
        <geom class="g_visual" type="box" pos="-0.016 0 0.17" size="0.008 0.014 0.045" rgba="0.3 0.3 0.33 1"/>
        <geom name="finger_left_col" class="g_collision" type="box" pos="-0.016 0 0.17" size="0.008 0.014 0.045"/>
        <geom name="pad_left" class="pad" pos="-0.004 0 0.19"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <tendon>
    <!-- opening width between the pads [m] -->
    <fixed name="width">
      <joint joint="finger_right_joint" coef="1"/>
      <joint joint="finger_left_joint" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint joint1="finger_left_joint" joint2="finger_right_joint" polycoef="0 1 0 0 0"
           solref="0.004 1"/>
  </equality>

  <actuator>
    <!-- force-limited position servo on the width; commanded past closed to squeeze at the limit -->
    <position name="fingers" tendon="width" kp="4000" kv="30" ctrlrange="-0.02 0.14"
              forcerange="-100 100"/>
  </actuator>
</mujoco>
