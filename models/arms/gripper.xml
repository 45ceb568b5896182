<!--
  gripper.xml - a bare two-finger tool: a jointless palm with the TCP site `tcp`
  0.1034 m out along its z (between the fingertips), and two fingers on slides
  (side branches: not on the flange -> tcp path).  Attach its `hand` body at an
  arm's flange site (jaxcollab.mounting's `tool` argument).
-->
<mujoco model="gripper">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <geom type="box" contype="0" conaffinity="0" group="1" density="0" rgba="0.3 0.3 0.3 1"/>
    <joint type="slide" range="0 0.04" armature="0.01" damping="1"/>
  </default>
  <worldbody>
    <body name="hand" quat="0.9238795 0 0 -0.3826834">
      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
      <geom size="0.03 0.1 0.03" pos="0 0 0.03"/>
      <site name="tcp" pos="0 0 0.1034" size="0.01" rgba="1 0 0 1"/>
      <body name="left_finger" pos="0 0 0.0584">
        <joint name="finger_left" axis="0 1 0"/>
        <inertial pos="0 0.01 0.02" mass="0.015" diaginertia="2e-6 2e-6 1e-6"/>
        <geom size="0.01 0.01 0.025" pos="0 0.01 0.025"/>
      </body>
      <body name="right_finger" pos="0 0 0.0584">
        <joint name="finger_right" axis="0 -1 0"/>
        <inertial pos="0 -0.01 0.02" mass="0.015" diaginertia="2e-6 2e-6 1e-6"/>
        <geom size="0.01 0.01 0.025" pos="0 -0.01 0.025"/>
      </body>
    </body>
  </worldbody>
</mujoco>
