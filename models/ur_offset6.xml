<!--
  ur_offset6.xml - a 6R offset-wrist arm (UR5-like) on a planar mobile base, for
  kinematics tests of jaxcollab's model loader.  Structurally unlike mobile_lwr4.xml
  on purpose:
    * body frames are NOT the DH frames: bodies are rotated with quats, joint axes are
      along local x, y, z and, in wrist_2_link, along a tilted axis (0, 0.5, 0.866);
    * two joints have their anchor away from the body origin (`pos`): shoulder_lift
      (along its axis) and elbow (0.2 m off the axis line, perpendicular);
    * the TCP is a site in a jointless `gripper` body, offset from the flange
      (0.01 m sideways, 0.14 m out) and rotated (Rz(45 deg) Ry(15 deg));
    * side branches that are NOT on the base -> tcp path: a forearm camera on hinge
      `cam_tilt`, and two gripper fingers on slides `finger_l`, `finger_r`;
    * inertias given both as diaginertia and (wrist_2_link) as fullinertia.

  Kinematics: with MuJoCo qpos (shoulder_pan .. wrist_3) = DH theta_1..6, the tcp
  pose in B is exactly
      T_B0 * prod_i [Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)] * T_tool
  with the UR5 DH table
      d     = (0.089159, 0, 0, 0.10915, 0.09465, 0.0823) m
      a     = (0, -0.425, -0.39225, 0, 0, 0) m
      alpha = (pi/2, 0, 0, pi/2, -pi/2, 0),
      T_B0  = mount `ur_base_link`: pos (0.15, 0, 0.4) in B, quat Rz(pi) = (0 0 0 1),
      T_tool = Tx(0.01) Tz(0.14) Rz(pi/4) Ry(pi/12)   (in DH frame 6 = the flange).
  (checked to ~1e-15 in check_models.py).  Each body frame is DH frame (i-1), turned
  by theta_i, times a fixed transform X_i; body pos/quat = X_{i-1}^-1 A_{i-1} X_i.

  Frames: W world; B = body `base` (centre of its 0.6 x 0.6 x 0.8 m box, at W (0, 0,
  0.4) for qpos = 0); T = site `tcp`.  The q = 0 pose stretches the arm horizontally
  along +x of B (singular).  Angles in radians.

  Contact groups as in mobile_lwr4.xml: floor and base box make no contacts
  (contype = conaffinity = 0); arm capsules are group 3, contype 1, conaffinity 0;
  visual geoms are group 1/2 with no contacts and no mass.
  gravcomp="1" on every arm body (holds still under a zero velocity command).
-->
<mujoco model="ur_offset6">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="base_joint">
      <joint limited="false" armature="2" damping="5"/>
    </default>
    <default class="ur">
      <joint type="hinge" limited="true" armature="0.1" range="-6.283185307179586 6.283185307179586"/>
      <default class="ur_wrist">
        <joint armature="0.02"/>
      </default>
      <default class="ur_visual">
        <geom type="capsule" group="1" contype="0" conaffinity="0" density="0"
              rgba="0.7 0.75 0.8 1"/>
        <default class="ur_visual_dark">
          <geom rgba="0.15 0.2 0.3 1"/>
        </default>
      </default>
      <default class="ur_collision">
        <geom type="capsule" group="3" contype="1" conaffinity="0" density="0"
              rgba="0.9 0.3 0.3 0.4"/>
      </default>
      <default class="ur_servo">
        <velocity ctrllimited="true" ctrlrange="-3.14 3.14" forcelimited="true"/>
      </default>
      <default class="finger">
        <joint type="slide" range="0 0.04" armature="0.01" damping="1"/>
        <geom type="box" size="0.008 0.006 0.025" group="1" contype="0" conaffinity="0"
              density="0" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
    <default class="base_servo">
      <velocity ctrllimited="true" forcelimited="true"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.25 0.27 0.30" rgb2="0.32 0.34 0.37"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"
          contype="0" conaffinity="0" group="0"/>

    <!-- ================= mobile base: frame B ================= -->
    <body name="base" pos="0 0 0.4">
      <joint name="base_x" class="base_joint" type="slide" axis="1 0 0"/>
      <joint name="base_y" class="base_joint" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" class="base_joint" type="hinge" axis="0 0 1" armature="1"/>
      <!-- 0.6 x 0.6 x 0.8 m box centred at B, 120 kg, inertia from the geom -->
      <geom name="base_body" type="box" size="0.3 0.3 0.4" mass="120"
            contype="0" conaffinity="0" group="2" rgba="0.55 0.58 0.62 0.6"/>

      <!-- arm base = DH frame 0: on the top face, turned by pi about z so that the
           arm's zero pose stretches along +x of B (UR zero pose lies along -x0) -->
      <body name="ur_base_link" childclass="ur" pos="0.15 0 0.4" quat="0 0 0 1" gravcomp="1">
        <inertial pos="0 0 0.045" mass="4.0" diaginertia="0.008325 0.008325 0.01125"/>
        <geom name="ur_base_v" class="ur_visual_dark" type="cylinder" fromto="0 0 0 0 0 0.06"
              size="0.075"/>

        <!-- X_1 = identity: body frame = DH frame 0 turned by theta_1 -->
        <body name="shoulder_link" gravcomp="1">
          <joint name="shoulder_pan" axis="0 0 1"/>
          <inertial pos="0 0 0.0445795" mass="3.7" diaginertia="0.0058275 0.0058275 0.00666"/>
          <geom name="shoulder_v" class="ur_visual" fromto="0 0 0.03 0 0 0.089159" size="0.06"/>
          <geom name="shoulder_c" class="ur_collision" fromto="0 0 0.03 0 0 0.089159" size="0.06"/>

          <!-- X_2 = Rx(pi/2), origin 0.13585 along the joint axis: local +y is the
               axis and the joint anchor sits at (0, -0.13585, 0) -->
          <body name="upper_arm_link" pos="0 -0.13585 0.089159" quat="0 1 0 0" gravcomp="1">
            <joint name="shoulder_lift" axis="0 1 0" pos="0 -0.13585 0"/>
            <inertial pos="-0.2125 0 0" mass="8.393"
                      diaginertia="0.0151074 0.133886 0.133886"/>
            <geom name="upper_arm_v" class="ur_visual" fromto="0 0 0 -0.425 0 0" size="0.055"/>
            <geom name="shoulder_lift_v" class="ur_visual_dark" type="cylinder"
                  fromto="0 -0.06 0 0 0.06 0" size="0.062"/>
            <geom name="upper_arm_c" class="ur_collision" fromto="0 0 0 -0.425 0 0" size="0.06"/>

            <!-- X_3 = Rx(pi/2) Rz(pi/2), origin at the forearm's middle: local +x is the
                 elbow axis, which passes 0.2 m from the body origin -->
            <body name="forearm_link" pos="-0.625 -0.1197 0"
                  quat="0.7071067811865476 0 0 0.7071067811865475" gravcomp="1">
              <joint name="elbow" axis="1 0 0" pos="-0.01615 -0.2 0"
                     range="-3.141592653589793 3.141592653589793"/>
              <inertial pos="0 -0.003875 0" mass="2.275"
                        diaginertia="0.0305912 0.00284375 0.0305912"/>
              <geom name="forearm_v" class="ur_visual" fromto="0 -0.2 0 0 0.19225 0" size="0.045"/>
              <geom name="elbow_v" class="ur_visual_dark" type="cylinder"
                    fromto="-0.06 -0.2 0 0.06 -0.2 0" size="0.052"/>
              <geom name="forearm_c" class="ur_collision" fromto="0 -0.2 0 0 0.19225 0" size="0.05"/>

              <!-- side branch (not on the tcp path): tilting forearm camera -->
              <body name="forearm_camera" pos="0 0.02 0.07" gravcomp="1">
                <joint name="cam_tilt" axis="1 0 0" range="-1 1" armature="0.001"/>
                <inertial pos="0 0 0.02" mass="0.12" diaginertia="0.000037 0.000037 0.000024"/>
                <geom name="camera_v" class="ur_visual_dark" type="box" size="0.02 0.03 0.02"
                      pos="0 0 0.02"/>
                <camera name="forearm_cam" pos="0 0.03 0.02" xyaxes="1 0 0 0 0 1" fovy="60"/>
              </body>

              <!-- X_4 = Rx(pi/2) Ry(pi/2): local +y is the wrist_1 axis -->
              <body name="wrist_1_link" pos="-0.01615 0.19225 0" quat="0.5 0.5 0.5 -0.5" gravcomp="1">
                <joint name="wrist_1" class="ur_wrist" axis="0 1 0"/>
                <inertial pos="0 0.06265 0" mass="1.219"
                          diaginertia="0.00149571 0.00123424 0.00149571"/>
                <geom name="wrist_1_v" class="ur_visual_dark" type="cylinder"
                      fromto="0 -0.045 0 0 0.10915 0" size="0.045"/>
                <geom name="wrist_1_c" class="ur_collision" fromto="0 -0.045 0 0 0.10915 0" size="0.045"/>

                <!-- X_5 = Rx(pi/6): the wrist_2 axis is TILTED in this body's frame;
                     inertia given as fullinertia (cylinder along that axis) -->
                <body name="wrist_2_link" pos="0 0.10915 0"
                      quat="0.6830127018922194 0.1830127018922193 -0.6830127018922193 0.18301270189221927"
                      gravcomp="1">
                  <joint name="wrist_2" class="ur_wrist" axis="0 0.5 0.8660254037844387"/>
                  <inertial pos="0 0.0236625 0.0409847" mass="1.219"
                            fullinertia="0.00152717 0.00145393 0.00130747 0 0 -0.000126842"/>
                  <geom name="wrist_2_v" class="ur_visual" type="cylinder"
                        fromto="0 0 0 0 0.047325 0.08196930446819713" size="0.045"/>
                  <geom name="wrist_2_c" class="ur_collision"
                        fromto="0 0 0 0 0.047325 0.08196930446819713" size="0.045"/>

                  <!-- X_6 = Rz(pi/2) -->
                  <body name="wrist_3_link"
                        pos="0 0.047325 0.08196930446819713"
                        quat="-0.35355339059327384 0.6123724356957945 -0.6123724356957946 -0.35355339059327384"
                        gravcomp="1">
                    <joint name="wrist_3" class="ur_wrist" axis="0 0 1"/>
                    <inertial pos="0 0 0.04115" mass="0.1879"
                              diaginertia="0.000181218 0.000181218 0.00015032"/>
                    <geom name="wrist_3_v" class="ur_visual_dark" type="cylinder"
                          fromto="0 0 0 0 0 0.0823" size="0.04"/>
                    <geom name="wrist_3_c" class="ur_collision" fromto="0 0 0 0 0 0.0823" size="0.04"/>

                    <!-- jointless gripper; its frame = DH frame 6 (the flange) -->
                    <body name="gripper" pos="0 0 0.0823"
                          quat="0.7071067811865476 0 0 -0.7071067811865475" gravcomp="1">
                      <inertial pos="0 0 0.03" mass="0.6" diaginertia="0.00042 0.00042 0.00048"/>
                      <geom name="palm_v" class="ur_visual_dark" type="box" size="0.03 0.04 0.02"
                            pos="0 0 0.02"/>
                      <geom name="palm_c" class="ur_collision" fromto="0 -0.03 0.02 0 0.03 0.02"
                            size="0.03"/>
                      <!-- TCP = flange * Tx(0.01) Tz(0.14) Rz(pi/4) Ry(pi/12) -->
                      <site name="tcp" pos="0.01 0 0.14"
                            quat="0.9159756150367535 -0.04995021125231481 0.1205904774487396 0.3794095225512603"
                            size="0.008" rgba="1 0 0 1"/>

                      <!-- side branches (not on the tcp path): the two fingers -->
                      <body name="finger_left" pos="0 0.012 0.065" gravcomp="1">
                        <joint name="finger_l" class="finger" axis="0 1 0"/>
                        <inertial pos="0 0 0" mass="0.05"
                                  diaginertia="1.16667e-05 1.16667e-05 2.5e-06"/>
                        <geom name="finger_l_v" class="finger"/>
                      </body>
                      <body name="finger_right" pos="0 -0.012 0.065" gravcomp="1">
                        <joint name="finger_r" class="finger" axis="0 -1 0"/>
                        <inertial pos="0 0 0" mass="0.05"
                                  diaginertia="1.16667e-05 1.16667e-05 2.5e-06"/>
                        <geom name="finger_r_v" class="finger"/>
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
    <velocity name="act_base_x" class="base_servo" joint="base_x" kv="10000"
              ctrlrange="-1 1" forcerange="-3000 3000"/>
    <velocity name="act_base_y" class="base_servo" joint="base_y" kv="10000"
              ctrlrange="-1 1" forcerange="-3000 3000"/>
    <velocity name="act_base_yaw" class="base_servo" joint="base_yaw" kv="3000"
              ctrlrange="-1 1" forcerange="-1500 1500"/>
    <velocity name="act_shoulder_pan" class="ur_servo" joint="shoulder_pan" kv="600" forcerange="-150 150"/>
    <velocity name="act_shoulder_lift" class="ur_servo" joint="shoulder_lift" kv="600" forcerange="-150 150"/>
    <velocity name="act_elbow" class="ur_servo" joint="elbow" kv="300" forcerange="-150 150"/>
    <velocity name="act_wrist_1" class="ur_servo" joint="wrist_1" kv="50" forcerange="-28 28"/>
    <velocity name="act_wrist_2" class="ur_servo" joint="wrist_2" kv="50" forcerange="-28 28"/>
    <velocity name="act_wrist_3" class="ur_servo" joint="wrist_3" kv="50" forcerange="-28 28"/>
    <velocity name="act_cam_tilt" class="ur_servo" joint="cam_tilt" kv="1" ctrlrange="-1 1"
              forcerange="-2 2"/>
    <velocity name="act_finger_l" class="ur_servo" joint="finger_l" kv="50" ctrlrange="-0.1 0.1"
              forcerange="-20 20"/>
    <velocity name="act_finger_r" class="ur_servo" joint="finger_r" kv="50" ctrlrange="-0.1 0.1"
              forcerange="-20 20"/>
  </actuator>

  <keyframe>
    <!-- qpos order follows the tree: base_x base_y base_yaw | shoulder_pan shoulder_lift
         elbow | cam_tilt | wrist_1 wrist_2 wrist_3 | finger_l finger_r.
         Arm (deg): 0, -60, 110, -140, -90, 0 (elbow up, tool roughly down, TCP at
         B (0.709, 0.099, 0.334)); camera level, gripper half open. -->
    <key name="home"
         qpos="0 0 0  0 -1.0471975511965976 1.9198621771937625  0
               -2.443460952792061 -1.5707963267948966 0  0.02 0.02"/>
  </keyframe>
</mujoco>
