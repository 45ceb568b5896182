<!--
  mobile_lwr4.xml - reference robot of jaxcollab (Navarro et al., IROS 2017):
  a KUKA LWR4 (7R) mounted on an omnidirectional mobile base (Neobotix MPO700),
  the base being modelled as a planar 3-DOF joint set (slide x, slide y, hinge z).

  Frames
    W  world.  Floor plane at z = 0.
    B  body `base`: origin at the centre of the 1 x 1 x 2 m base box, placed at
       W (0, 0, 1.0) for qpos = 0.  x forward, y left, z up.
    0  body `lwr_mount` = DH frame 0 of the arm (see the mount comment below).
    1..6  body `link{i+1}` frame = DH frame i (body link1 = DH frame 0 rotated by q1).
    T  site `tcp` in `link7` at (0, 0, d7) = DH frame 7 (the flange).

  Arm kinematics: standard DH, all a_i = 0,
      d     = (0.3105, 0, 0.4, 0, 0.39, 0, 0.078) m
      alpha = (pi/2, -pi/2, -pi/2, pi/2, pi/2, -pi/2, 0)
      frame_i = frame_{i-1} Rz(q_i) Tz(d_i) Rx(alpha_i);  joint i turns about z_{i-1}.
  Body link{i} carries hinge j{i} about its local z; body link{i+1} sits in link{i}
  at pos (0, 0, d_i) with quat Rx(alpha_i):
      Rx(+pi/2) = quat (0.7071067811865476,  0.7071067811865476, 0, 0)
      Rx(-pi/2) = quat (0.7071067811865476, -0.7071067811865476, 0, 0)
  MuJoCo's site pose equals the DH product to ~1e-15 (checked for random q).

  All angles in this file are in RADIANS (compiler angle="radian").

  Contact groups
    floor      : visual only (contype 0, conaffinity 0).
    base_body  : the 1x1x2 m box, contype 0, conaffinity 0: it never generates
                 contacts (the paper handles base self-collision with the virtual
                 TCP sphere, not with contacts).
    arm        : capsules in geom group 3, contype 1, conaffinity 0: they collide only
                 with geoms that have conaffinity 1 (e.g. obstacles a user adds to the
                 world), never with each other, the base box or the floor.
    visuals    : geom group 1 (arm) / group 2 (base), contype 0, conaffinity 0, no mass.

  Gravity: the arm links (and the mount) have gravcomp="1", as the real LWR4's joint
  controller compensates gravity internally; the velocity servos then only fight
  inertia and Coriolis forces, and a zero velocity command holds the arm still.
-->
<mujoco model="mobile_lwr4">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <default class="base_joint">
      <!-- unlimited; world-frame slides (x, y) then the yaw hinge: see README -->
      <joint limited="false" armature="5" damping="10"/>
    </default>
    <default class="lwr">
      <!-- armature ~ reflected rotor inertia of the harmonic-drive joints -->
      <joint type="hinge" axis="0 0 1" limited="true" damping="0" armature="0.2"/>
      <default class="lwr_visual">
        <geom type="capsule" group="1" contype="0" conaffinity="0" density="0"
              rgba="1.0 0.45 0.0 1"/>
        <default class="lwr_visual_grey">
          <geom rgba="0.6 0.6 0.6 1"/>
        </default>
      </default>
      <default class="lwr_collision">
        <geom type="capsule" group="3" contype="1" conaffinity="0" density="0"
              rgba="0.2 0.6 0.9 0.4"/>
      </default>
      <!-- arm velocity servos: ctrlrange = manufacturer's joint velocity limits -->
      <default class="lwr_servo">
        <velocity ctrllimited="true" forcelimited="true"/>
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
    <light name="spot" pos="3 -3 4" dir="-0.6 0.6 -0.6"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"
          contype="0" conaffinity="0" group="0"/>

    <!-- ================= mobile base: frame B ================= -->
    <body name="base" pos="0 0 1.0">
      <joint name="base_x" class="base_joint" type="slide" axis="1 0 0"/>
      <joint name="base_y" class="base_joint" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" class="base_joint" type="hinge" axis="0 0 1" armature="2"/>
      <!-- 1 x 1 x 2 m body box centred at the B origin; mass 200 kg, inertia from the
           geom (83.3, 83.3, 33.3 kg m^2).  No contacts (contype = conaffinity = 0). -->
      <geom name="base_body" type="box" size="0.5 0.5 1" mass="200"
            contype="0" conaffinity="0" group="2" rgba="0.55 0.58 0.62 0.6"/>
      <site name="base_frame" pos="0 0 0" size="0.02" rgba="1 1 1 1"/>

      <!-- ============ LWR4 mount (DH frame 0), jointless ============
           pos  (0.52, 0, 0.5) in B: on the front face (x = 0.5) with a 0.02 m
                standoff plate, half way up the box (world z = 1.5).
           quat Ry(+pi/2) = (0.7071067811865476, 0, 0.7071067811865476, 0):
                z0 = +x_B (joint-1 axis horizontal, pointing forward),
                x0 = -z_B (down), y0 = +y_B.
           So q = 0 stretches the arm straight forward along +x_B (singular), and
           j2 (axis -y_B at q1 = 0) pitches the upper arm: q2 < 0 tilts it down.
           The shoulder (j2/j3 axes) is at B (0.8305, 0, 0.5). -->
      <body name="lwr_mount" childclass="lwr" pos="0.52 0 0.5"
            quat="0.7071067811865476 0 0.7071067811865476 0" gravcomp="1">
        <!-- arm base, cylinder approx. m 2.6 kg, r 0.07, L 0.11 along z -->
        <inertial pos="0 0 0.055" mass="2.6" diaginertia="0.00580667 0.00580667 0.00637"/>
        <geom name="mount_plate_v" class="lwr_visual_grey" type="cylinder"
              fromto="0 0 -0.02 0 0 0" size="0.09"/>
        <geom name="link0_v" class="lwr_visual_grey" fromto="0 0 0 0 0 0.11" size="0.07"/>
        <geom name="link0_c" class="lwr_collision" fromto="0 0 0 0 0 0.11" size="0.07"/>

        <!-- link1 = DH frame 0 turned by q1; d1 = 0.3105 up to the shoulder.
             cylinder approx. m 2.0, r 0.07, L 0.2005 along z -->
        <body name="link1" gravcomp="1">
          <joint name="j1" range="-2.9670597283903604 2.9670597283903604"/>
          <inertial pos="0 0 0.21025" mass="2.0" diaginertia="0.00915004 0.00915004 0.0049"/>
          <geom name="link1_v" class="lwr_visual" fromto="0 0 0.11 0 0 0.3105" size="0.07"/>
          <geom name="link1_c" class="lwr_collision" fromto="0 0 0.11 0 0 0.3105" size="0.07"/>

          <!-- link2 = DH frame 1 turned by q2 (origin: shoulder); the upper arm runs
               along +y here.  cylinder approx. m 2.0, r 0.07, L 0.2 along y -->
          <body name="link2" pos="0 0 0.3105" quat="0.7071067811865476 0.7071067811865476 0 0"
                gravcomp="1">
            <joint name="j2" range="-2.0943951023931953 2.0943951023931953"/>
            <inertial pos="0 0.1 0" mass="2.0" diaginertia="0.00911667 0.0049 0.00911667"/>
            <geom name="link2_v" class="lwr_visual" fromto="0 0 0 0 0.2 0" size="0.07"/>
            <geom name="link2_c" class="lwr_collision" fromto="0 0 0 0 0.2 0" size="0.07"/>

            <!-- link3 = DH frame 2 turned by q3 (d2 = 0); upper arm along +z to the
                 elbow at d3 = 0.4.  cylinder approx. m 2.0, r 0.07, L 0.2 along z -->
            <body name="link3" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0"
                  gravcomp="1">
              <joint name="j3" armature="0.15" range="-2.9670597283903604 2.9670597283903604"/>
              <inertial pos="0 0 0.3" mass="2.0" diaginertia="0.00911667 0.00911667 0.0049"/>
              <geom name="link3_v" class="lwr_visual" fromto="0 0 0.2 0 0 0.4" size="0.07"/>
              <geom name="link3_c" class="lwr_collision" fromto="0 0 0.2 0 0 0.4" size="0.07"/>

              <!-- link4 = DH frame 3 turned by q4 (origin: elbow); the forearm runs
                   along -y here.  cylinder approx. m 2.0, r 0.07, L 0.2 along y -->
              <body name="link4" pos="0 0 0.4" quat="0.7071067811865476 -0.7071067811865476 0 0"
                    gravcomp="1">
                <joint name="j4" armature="0.15" range="-2.0943951023931953 2.0943951023931953"/>
                <inertial pos="0 -0.1 0" mass="2.0" diaginertia="0.00911667 0.0049 0.00911667"/>
                <geom name="link4_v" class="lwr_visual" fromto="0 0 0 0 -0.2 0" size="0.07"/>
                <geom name="link4_c" class="lwr_collision" fromto="0 0 0 0 -0.2 0" size="0.07"/>

                <!-- link5 = DH frame 4 turned by q5 (d4 = 0); forearm along +z to the
                     wrist centre at d5 = 0.39.  cylinder approx. m 1.8, r 0.06, L 0.19 -->
                <body name="link5" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0"
                      gravcomp="1">
                  <joint name="j5" armature="0.05" range="-2.9670597283903604 2.9670597283903604"/>
                  <inertial pos="0 0 0.295" mass="1.8" diaginertia="0.007035 0.007035 0.00324"/>
                  <geom name="link5_v" class="lwr_visual" fromto="0 0 0.2 0 0 0.39" size="0.06"/>
                  <geom name="link5_c" class="lwr_collision" fromto="0 0 0.2 0 0 0.39" size="0.06"/>

                  <!-- link6 = DH frame 5 turned by q6 (origin: wrist centre); wrist
                       housing along the j6 axis.  cylinder approx. m 1.6, r 0.06, L 0.08 -->
                  <body name="link6" pos="0 0 0.39" quat="0.7071067811865476 0.7071067811865476 0 0"
                        gravcomp="1">
                    <joint name="j6" armature="0.05" range="-2.0943951023931953 2.0943951023931953"/>
                    <inertial pos="0 0 0" mass="1.6" diaginertia="0.00229333 0.00229333 0.00288"/>
                    <geom name="link6_v" class="lwr_visual_grey" fromto="0 0 -0.04 0 0 0.04" size="0.06"/>
                    <geom name="link6_c" class="lwr_collision" fromto="0 0 -0.04 0 0 0.04" size="0.06"/>

                    <!-- link7 = DH frame 6 turned by q7 (d6 = 0); flange at d7 = 0.078.
                         cylinder approx. m 1.0, r 0.045, L 0.038 along z -->
                    <body name="link7" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0"
                          gravcomp="1">
                      <joint name="j7" armature="0.05" range="-2.9670597283903604 2.9670597283903604"/>
                      <inertial pos="0 0 0.059" mass="1.0" diaginertia="0.000626583 0.000626583 0.0010125"/>
                      <geom name="link7_v" class="lwr_visual_grey" type="cylinder"
                            fromto="0 0 0.04 0 0 0.078" size="0.045"/>
                      <geom name="link7_c" class="lwr_collision" fromto="0 0 0.04 0 0 0.078" size="0.045"/>
                      <!-- TCP = DH frame 7 (flange), alpha7 = 0: no rotation -->
                      <site name="tcp" pos="0 0 0.078" size="0.01" rgba="1 0 0 1"/>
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

  <!-- Velocity servos: force = kv (ctrl - qdot), clipped to forcerange.
       Arm ctrlrange = velocity limits 110, 110, 128, 128, 204, 184, 184 deg/s;
       arm forcerange = LWR4 torque limits 176, 176, 100, 100, 100, 38, 38 N m.
       Base: +-1 m/s (x, y: WORLD-frame slide rates), +-1 rad/s (yaw). -->
  <actuator>
    <velocity name="act_base_x" class="base_servo" joint="base_x" kv="20000"
              ctrlrange="-1 1" forcerange="-4000 4000"/>
    <velocity name="act_base_y" class="base_servo" joint="base_y" kv="20000"
              ctrlrange="-1 1" forcerange="-4000 4000"/>
    <velocity name="act_base_yaw" class="base_servo" joint="base_yaw" kv="5000"
              ctrlrange="-1 1" forcerange="-2000 2000"/>
    <velocity name="act_j1" class="lwr_servo" joint="j1" kv="800"
              ctrlrange="-1.9198621771937625 1.9198621771937625" forcerange="-176 176"/>
    <velocity name="act_j2" class="lwr_servo" joint="j2" kv="800"
              ctrlrange="-1.9198621771937625 1.9198621771937625" forcerange="-176 176"/>
    <velocity name="act_j3" class="lwr_servo" joint="j3" kv="400"
              ctrlrange="-2.234021442552742 2.234021442552742" forcerange="-100 100"/>
    <velocity name="act_j4" class="lwr_servo" joint="j4" kv="400"
              ctrlrange="-2.234021442552742 2.234021442552742" forcerange="-100 100"/>
    <velocity name="act_j5" class="lwr_servo" joint="j5" kv="200"
              ctrlrange="-3.5604716740684323 3.5604716740684323" forcerange="-100 100"/>
    <velocity name="act_j6" class="lwr_servo" joint="j6" kv="100"
              ctrlrange="-3.2114058236695664 3.2114058236695664" forcerange="-38 38"/>
    <velocity name="act_j7" class="lwr_servo" joint="j7" kv="100"
              ctrlrange="-3.2114058236695664 3.2114058236695664" forcerange="-38 38"/>
  </actuator>

  <!-- home: base at the origin; arm planar (q1 = q3 = q5 = q7 = 0) with the elbow bent
       forward: q2 = -42 deg, q4 = 94 deg, q6 = 61 deg.  TCP at B (0.867, 0, -0.114),
       tool z axis down, tilted 15 deg forward: (sin 15, 0, -cos 15) in B. -->
  <keyframe>
    <key name="home"
         qpos="0 0 0  0 -0.7330382858376184 0 1.6406094968746698 0 1.064650843716541 0"
         ctrl="0 0 0  0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
