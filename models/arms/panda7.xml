<!--
  panda7.xml - a bare 7R arm with an offset elbow and a non-spherical wrist (the
  Franka Emika Panda's kinematics, modified DH of Craig):
      a_{i-1} = (0, 0, 0, 0.0825, -0.0825, 0, 0.088) m
      d_i     = (0.333, 0, 0.316, 0, 0.384, 0, 0) m, flange d = 0.107 m
      alpha_{i-1} = (0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2)
  Body link{i} = frame_{i-1} Rx(alpha_{i-1}) Tx(a_{i-1}) Tz(d_i); hinge j{i} about
  its local z.  Written in the style of the MuJoCo Menagerie's Panda (no base, no
  floor, position servos, velocity limits in the comments only, a `home` keyframe),
  with no hand: the flange site `flange` is where a tool goes (models/arms/gripper.xml).
  Joint ranges are the Panda's; velocity limits 2.175 rad/s (j1-j4), 2.61 (j5-j7).
  Angles in radians.
-->
<mujoco model="panda7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint axis="0 0 1" armature="0.1" damping="1"/>
      <general biastype="affine" gainprm="2000" biasprm="0 -2000 -200" forcerange="-87 87"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0" rgba="0.95 0.95 0.95 1"/>
      <default class="panda_wrist">
        <general gainprm="500" biasprm="0 -500 -50" forcerange="-12 12"/>
        <geom rgba="0.25 0.25 0.25 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial pos="-0.04 0 0.05" mass="0.63" diaginertia="0.003 0.003 0.003"/>
      <geom fromto="0 0 0 0 0 0.15" size="0.07"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="j1" range="-2.8973 2.8973"/>
        <inertial pos="0 -0.03 -0.07" mass="4.97" diaginertia="0.70 0.70 0.009"/>
        <geom fromto="0 0 -0.18 0 0 0" size="0.065"/>
        <body name="link2" quat="1 -1 0 0">
          <joint name="j2" range="-1.7628 1.7628"/>
          <inertial pos="0 -0.07 0.03" mass="0.65" diaginertia="0.008 0.028 0.026"/>
          <geom fromto="0 0 -0.06 0 0 0.06" size="0.065"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="j3" range="-2.8973 2.8973"/>
            <inertial pos="0.044 0.025 -0.038" mass="3.23" diaginertia="0.037 0.036 0.011"/>
            <geom fromto="0 0 -0.2 0 0 0" size="0.06"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <joint name="j4" range="-3.0718 -0.0698"/>
              <inertial pos="-0.039 0.095 0.015" mass="3.59" diaginertia="0.026 0.019 0.029"/>
              <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <joint name="j5" range="-2.8973 2.8973"/>
                <inertial pos="0 0.04 -0.11" mass="1.23" diaginertia="0.036 0.029 0.009"/>
                <geom fromto="0 0 -0.26 0 0 -0.05" size="0.055"/>
                <body name="link6" quat="1 1 0 0">
                  <joint name="j6" range="-0.0175 3.7525"/>
                  <inertial pos="0.06 -0.01 0.01" mass="1.67" diaginertia="0.002 0.004 0.005"/>
                  <geom class="panda_wrist" fromto="0 0 -0.04 0 0 0.04" size="0.055"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <joint name="j7" range="-2.8973 2.8973"/>
                    <inertial pos="0 0 0.08" mass="0.74" diaginertia="0.013 0.010 0.008"/>
                    <geom class="panda_wrist" fromto="0 0 -0.02 0 0 0.1" size="0.045"/>
                    <site name="flange" pos="0 0 0.107" size="0.01"/>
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
    <general class="panda" name="actuator1" joint="j1" ctrlrange="-2.8973 2.8973"/>
    <general class="panda" name="actuator2" joint="j2" ctrlrange="-1.7628 1.7628"/>
    <general class="panda" name="actuator3" joint="j3" ctrlrange="-2.8973 2.8973"/>
    <general class="panda" name="actuator4" joint="j4" ctrlrange="-3.0718 -0.0698"/>
    <general class="panda_wrist" name="actuator5" joint="j5" ctrlrange="-2.8973 2.8973"/>
    <general class="panda_wrist" name="actuator6" joint="j6" ctrlrange="-0.0175 3.7525"/>
    <general class="panda_wrist" name="actuator7" joint="j7" ctrlrange="-2.8973 2.8973"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853" ctrl="0 0 0 -1.57079 0 1.57079 -0.7853"/>
  </keyframe>
</mujoco>
