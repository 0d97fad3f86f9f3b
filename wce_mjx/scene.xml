<mujoco model="wce_grasp">
  <!-- The grasp world: a table, one object (body "block") and a parallel-jaw gripper.
       As written the block is the catalog's block 1, a 5 cm cube, and the file opens in
       MuJoCo's viewer:  python -m mujoco.viewer --mjcf=wce_mjx/scene.xml
       wce_mjx/scene.py builds every object's model from this file with mujoco.MjSpec: it
       replaces the block's geoms by the object's slots (class "slot": one box per cube, one
       convex mesh per part), gives the block the object's mass and inertia, and sets what
       EnvConfig decides (timestep, solver iterations, the fingers' force limit, MJX's
       max_contact_points). Every other physics value of the world is written here once. -->
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" cone="pyramidal" impratio="1" solver="Newton">
    <flag eulerdamp="disable"/>
  </option>
  <asset>
    <material name="table" rgba="0.6 0.6 0.6 1"/>
    <material name="block" rgba="0.85 0.25 0.2 1"/>
    <material name="gripper" rgba="0.2 0.2 0.8 1"/>
  </asset>
  <default>
    <geom condim="3" friction="1 0.005 0.0001" solref="0.01 1" solimp="0.9 0.95 0.001"/>
    <!-- the block's geoms collide with the table (contype 1) and the fingers (contype 4) -->
    <default class="slot">
      <geom contype="2" conaffinity="5" material="block"/>
    </default>
    <!-- geom group 3: the camera leaves the gripper out -->
    <default class="gripper">
      <geom group="3" material="gripper"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.5 0.5 0.01" contype="1" conaffinity="0"
          material="table"/>
    <body name="block" pos="0 0 0.025">
      <freejoint name="block"/>
      <geom name="cube0" class="slot" type="box" size="0.025 0.025 0.025"/>
    </body>
    <!-- gravity compensated; its origin is the palm's centre. The fingers close along the
         gripper's y axis (joint value = closing travel, 0 = open as placed here); scene.py
         reads the opening and the fingertips' depth below the palm from these geoms -->
    <body name="gripper" gravcomp="1">
      <joint name="gx" type="slide" axis="1 0 0"/>
      <joint name="gy" type="slide" axis="0 1 0"/>
      <joint name="gz" type="slide" axis="0 0 1"/>
      <joint name="gyaw" type="hinge" axis="0 0 1"/>
      <geom name="palm" class="gripper" type="box" size="0.02 0.06 0.01" contype="0"
            conaffinity="0" mass="0.5"/>
      <body name="finger_l" gravcomp="1">
        <joint name="finger_l" type="slide" axis="0 -1 0" armature="0.01"/>
        <geom name="finger_l" class="gripper" type="box" size="0.012 0.005 0.055"
              pos="0 0.0475 -0.065" contype="4" conaffinity="0" mass="0.05"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="finger_r" type="slide" axis="0 1 0" armature="0.01"/>
        <geom name="finger_r" class="gripper" type="box" size="0.012 0.005 0.055"
              pos="0 -0.0475 -0.065" contype="4" conaffinity="0" mass="0.05"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="gx" joint="gx" kp="10000" kv="200" forcerange="-100 100"/>
    <position name="gy" joint="gy" kp="10000" kv="200" forcerange="-100 100"/>
    <position name="gz" joint="gz" kp="10000" kv="200" forcerange="-30 100"/>
    <position name="gyaw" joint="gyaw" kp="50" kv="5"/>
    <position name="finger_l" joint="finger_l" kp="1000" kv="20"/>
    <position name="finger_r" joint="finger_r" kp="1000" kv="20"/>
  </actuator>
</mujoco>
