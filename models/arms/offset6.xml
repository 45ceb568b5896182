<!--
  offset6.xml - a bare 6R offset-wrist arm (UR10-like proportions), written in the
  style of the MuJoCo Menagerie's UR arms: no base, no floor, position servos, a
  `home` keyframe and a flange site `attachment_site`.  It is what a user brings;
  jaxcollab.mounting puts it on the mobile base.

  Structure: shoulder_pan about z; shoulder_lift, elbow and wrist_1 about parallel
  y axes (a planar 3R chain with 0.613 m and 0.571 m links, laterally offset by
  0.176 - 0.137 + 0.135 m); wrist_2 about z, wrist_3 about y; the flange site
  0.1 m out along y of wrist_3_link, its z axis along that y.  The wrist is not
  spherical (offset wrist), unlike the LWR4's.
  Angles in radians.
-->
<mujoco model="offset6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="arm">
      <joint axis="0 1 0" range="-6.283185 6.283185" armature="0.1" damping="0"/>
      <position ctrlrange="-6.283185 6.283185" kp="2000" kv="200" forcerange="-330 330"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0" rgba="0.7 0.72 0.75 1"/>
      <default class="wrist">
        <joint armature="0.02"/>
        <position kp="500" kv="50" forcerange="-56 56"/>
        <geom rgba="0.2 0.3 0.5 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="arm">
      <inertial pos="0 0 0.04" mass="4" diaginertia="0.006 0.006 0.009"/>
      <geom type="cylinder" fromto="0 0 0 0 0 0.09" size="0.09"/>
      <body name="shoulder_link" pos="0 0 0.181">
        <joint name="shoulder_pan" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="7.8" diaginertia="0.035 0.035 0.022"/>
        <geom fromto="0 0 -0.09 0 0 0.06" size="0.075"/>
        <body name="upper_arm_link" pos="0 0.176 0" quat="1 0 1 0">
          <joint name="shoulder_lift"/>
          <inertial pos="0 0 0.3065" mass="12.9" diaginertia="0.42 0.42 0.036"/>
          <geom fromto="0 0 0 0 0 0.613" size="0.06"/>
          <body name="forearm_link" pos="0 -0.137 0.613">
            <joint name="elbow" range="-3.1415 3.1415"/>
            <inertial pos="0 0 0.2855" mass="3.9" diaginertia="0.11 0.11 0.011"/>
            <geom fromto="0 0 0 0 0 0.571" size="0.045"/>
            <body name="wrist_1_link" pos="0 0 0.571" quat="1 0 1 0">
              <joint name="wrist_1" class="wrist"/>
              <inertial pos="0 0.135 0" mass="1.96" diaginertia="0.0036 0.0036 0.0036"/>
              <geom class="wrist" fromto="0 0 0 0 0.135 0" size="0.045"/>
              <body name="wrist_2_link" pos="0 0.135 0">
                <joint name="wrist_2" class="wrist" axis="0 0 1"/>
                <inertial pos="0 0 0.12" mass="1.96" diaginertia="0.0036 0.0036 0.0036"/>
                <geom class="wrist" fromto="0 0 0 0 0 0.12" size="0.045"/>
                <body name="wrist_3_link" pos="0 0 0.12">
                  <joint name="wrist_3" class="wrist"/>
                  <inertial pos="0 0.07 0" mass="0.2" diaginertia="0.0002 0.0002 0.0002"/>
                  <geom class="wrist" fromto="0 0 0 0 0.1 0" size="0.04" rgba="0.1 0.1 0.1 1"/>
                  <site name="attachment_site" pos="0 0.1 0" quat="-1 1 0 0" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="arm" name="shoulder_pan" joint="shoulder_pan"/>
    <position class="arm" name="shoulder_lift" joint="shoulder_lift"/>
    <position class="arm" name="elbow" joint="elbow" ctrlrange="-3.1415 3.1415"/>
    <position class="wrist" name="wrist_1" joint="wrist_1"/>
    <position class="wrist" name="wrist_2" joint="wrist_2"/>
    <position class="wrist" name="wrist_3" joint="wrist_3"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -1.5708 1.5708 -1.5708 -1.5708 0" ctrl="0 -1.5708 1.5708 -1.5708 -1.5708 0"/>
  </keyframe>
</mujoco>
