<mujoco model="wce_grasp">
  <!-- block {block_id} ({name}) -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt}" integrator="implicitfast" cone="pyramidal" impratio="1"
          solver="Newton" iterations="{solver_iterations}"
          ls_iterations="{ls_iterations}">
    <flag eulerdamp="disable"/>
  </option>
  <asset>
    <material name="table" rgba="0.6 0.6 0.6 1"/>
    <material name="block" rgba="0.85 0.25 0.2 1"/>
    <material name="gripper" rgba="0.2 0.2 0.8 1"/>{meshes}
  </asset>
  <default>
    <geom condim="3" friction="1 0.005 0.0001" solref="0.01 1" solimp="0.9 0.95 0.001"/>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.5 0.5 0.01" contype="1" conaffinity="0"
          material="table"/>
    <body name="block" pos="0 0 0.025">
      <freejoint name="block"/>
      <inertial pos="0 0 0" mass="{mass:.12g}" quat="{iquat}"
                diaginertia="{moments}"/>
      {cubes}
    </body>
    <body name="gripper" pos="0 0 0" gravcomp="1">
      <joint name="gx" type="slide" axis="1 0 0"/>
      <joint name="gy" type="slide" axis="0 1 0"/>
      <joint name="gz" type="slide" axis="0 0 1"/>
      <joint name="gyaw" type="hinge" axis="0 0 1"/>
      <geom name="palm" type="box" size="{palm_half}" contype="0" conaffinity="0"
            mass="{palm_mass}" group="{gripper_group}" material="gripper"/>
      <body name="finger_l" gravcomp="1">
        <joint name="finger_l" type="slide" axis="0 -1 0" armature="0.01"/>
        <geom name="finger_l" type="box" size="{fsize}" pos="0 {fy:.9g} {fz:.9g}" contype="4"
              conaffinity="0" mass="{finger_mass}" group="{gripper_group}" material="gripper"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="finger_r" type="slide" axis="0 1 0" armature="0.01"/>
        <geom name="finger_r" type="box" size="{fsize}" pos="0 {fy_neg:.9g} {fz:.9g}" contype="4"
              conaffinity="0" mass="{finger_mass}" group="{gripper_group}" material="gripper"/>
      </body>
    </body>
  </worldbody>{custom}
  <actuator>
    <position name="gx" joint="gx" kp="{xy_kp}" kv="{xy_kv}" forcerange="-{xy_force} {xy_force}"/>
    <position name="gy" joint="gy" kp="{xy_kp}" kv="{xy_kv}" forcerange="-{xy_force} {xy_force}"/>
    <position name="gz" joint="gz" kp="{xy_kp}" kv="{xy_kv}" forcerange="{z_force}"/>
    <position name="gyaw" joint="gyaw" kp="{yaw_kp}" kv="{yaw_kv}"/>
    <position name="finger_l" joint="finger_l" kp="{finger_kp}" kv="{finger_kv}"
              forcerange="-{grip_force} {grip_force}"/>
    <position name="finger_r" joint="finger_r" kp="{finger_kp}" kv="{finger_kv}"
              forcerange="-{grip_force} {grip_force}"/>
  </actuator>
</mujoco>
