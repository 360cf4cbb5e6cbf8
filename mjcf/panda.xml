<!-- Franka Emika Panda arm and Franka hand from primitive geoms, for MuJoCo 2.2.2.

     Kinematics: Franka's published joint origins and axes (modified DH:
     d1 = 0.333, d3 = 0.316, a3 = 0.0825, a4 = -0.0825, d5 = 0.384, a6 = 0.088,
     flange d = 0.107, hand rotated -45 deg about the flange axis), the real
     joint limits, approximate link masses and inertias.

     Control (naming contract of rmi):
       actuator1..7  position servos on joint1..7, ctrl = joint angle in rad
                     (general, biastype affine: force = kp (ctrl - q) - kv qdot,
                     clamped to Franka's torque limits 87 / 12 N m). The
                     damping is split: kv in the servo (inside the torque
                     limit, explicit, kept below h kv / I < 1 for the lightest
                     joint inertia) and a smaller joint damping that the Euler
                     integrator treats implicitly; together about critical
                     damping, and the arm can still move at ~1 rad/s within
                     the torque limits.
       gripper       position servo on the finger opening, ctrl = distance
                     between the finger pads in metres, 0 (closed) .. 0.08
                     (open); it squeezes with at most 20 N.
     Site tcp: the grasp centre between the fingertip pads, z out of the hand,
     y along the finger travel.

     This file loads on its own (the arm alone) and is also included
     textually by the scene generator (src/scene), which strips the
     <mujoco> wrapper, as MuJoCo's own <include> does. -->
<mujoco model="panda">
  <compiler angle="radian" balanceinertia="true"/>

  <default>
    <default class="panda">
      <joint type="hinge" axis="0 0 1" limited="true" armature="0.1"/>
      <geom contype="2" conaffinity="1" condim="3" group="1" rgba="0.93 0.93 0.93 1"
            friction="0.8 0.005 0.0001"/>
      <default class="panda_dark">
        <geom rgba="0.22 0.22 0.24 1"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" limited="true" armature="0.01"
               damping="10"/>
        <geom type="box" rgba="0.22 0.22 0.24 1"/>
        <default class="finger_pad">
          <geom condim="4" friction="1.5 0.02 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
                rgba="0.1 0.1 0.1 1"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.63" pos="-0.041 0 0.05" diaginertia="0.0032 0.0039 0.0043"/>
      <geom type="cylinder" fromto="0 0 0 0 0 0.14" size="0.07"/>
      <geom type="box" pos="-0.04 0 0.015" size="0.11 0.09 0.015" class="panda_dark"/>

      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.97" pos="0.0039 0.0021 -0.0476"
                  fullinertia="0.7034 0.7066 0.0091 -0.0001 0.0068 0.0192"/>
        <joint name="joint1" range="-2.8973 2.8973" damping="40"/>
        <geom type="capsule" fromto="0 0 -0.19 0 0 -0.06" size="0.06"/>
        <geom type="cylinder" fromto="0 -0.07 0 0 0.07 0" size="0.06" class="panda_dark"/>

        <body name="link2" quat="0.70710678 -0.70710678 0 0">
          <inertial mass="0.65" pos="-0.0031 -0.0287 0.0035"
                    fullinertia="0.0080 0.0281 0.0260 -0.0039 0.0103 0.0007"/>
          <joint name="joint2" range="-1.7628 1.7628" damping="40"/>
          <geom type="capsule" fromto="0 0 0 0 -0.19 0" size="0.06"/>

          <body name="link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <inertial mass="3.23" pos="0.0275 0.0393 -0.0665"
                      fullinertia="0.0372 0.0362 0.0108 -0.0048 -0.0114 -0.0128"/>
            <joint name="joint3" range="-2.8973 2.8973" damping="40"/>
            <geom type="capsule" fromto="0 0 -0.13 0 0 0" size="0.06"/>
            <geom type="capsule" fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <geom type="cylinder" fromto="0.0825 -0.065 0 0.0825 0.065 0" size="0.055"
                  class="panda_dark"/>

            <body name="link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <inertial mass="3.59" pos="-0.0532 0.1044 0.0275"
                        fullinertia="0.0259 0.0196 0.0283 0.0078 -0.0013 0.0086"/>
              <joint name="joint4" range="-3.0718 -0.0698" damping="40"/>
              <geom type="capsule" fromto="0 0 0 -0.0825 0.1 0" size="0.055"/>

              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <inertial mass="1.23" pos="-0.0120 0.0411 -0.0384"
                          fullinertia="0.0355 0.0295 0.0086 -0.0021 -0.0040 0.0002"/>
                <joint name="joint5" range="-2.8973 2.8973" damping="10"/>
                <geom type="capsule" fromto="0 0 -0.28 0 0 -0.08" size="0.05"/>
                <geom type="cylinder" fromto="0 -0.055 0 0 0.055 0" size="0.05"
                      class="panda_dark"/>
                <geom type="capsule" fromto="0 0 -0.08 0 0.04 -0.02" size="0.04"/>

                <body name="link6" quat="0.70710678 0.70710678 0 0">
                  <inertial mass="1.67" pos="0.0601 -0.0141 -0.0105"
                            fullinertia="0.0020 0.0044 0.0054 0.0001 -0.0012 0.0003"/>
                  <joint name="joint6" range="-0.0175 3.7525" damping="10"/>
                  <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.045"/>

                  <body name="link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <inertial mass="0.74" pos="0.0105 -0.0043 0.0616"
                              fullinertia="0.0125 0.0100 0.0048 -0.0004 -0.0012 -0.0007"/>
                    <joint name="joint7" range="-2.8973 2.8973" damping="10"/>
                    <geom type="cylinder" fromto="0 0 -0.03 0 0 0.1" size="0.045" class="panda_dark"/>

                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" pos="0 0 0.03" size="0.025 0.095 0.028"/>
                      <site name="tcp" pos="0 0 0.1034" size="0.005" rgba="1 0.5 0 1" group="3"/>

                      <body name="left_finger" pos="0 0 0.0584">
                        <inertial mass="0.015" pos="0 0.01 0.03" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom name="left_finger_body" class="finger" pos="0 0.014 0.018"
                              size="0.0085 0.008 0.018"/>
                        <geom name="left_pad" class="finger_pad" pos="0 0.003 0.045"
                              size="0.0085 0.003 0.01"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                        <inertial mass="0.015" pos="0 0.01 0.03" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint2" class="finger"/>
                        <geom name="right_finger_body" class="finger" pos="0 0.014 0.018"
                              size="0.0085 0.008 0.018"/>
                        <geom name="right_pad" class="finger_pad" pos="0 0.003 0.045"
                              size="0.0085 0.003 0.01"/>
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

  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <tendon>
    <!-- Length of "split" = distance between the finger pads (m). -->
    <fixed name="split">
      <joint joint="finger_joint1" coef="1"/>
      <joint joint="finger_joint2" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" polycoef="0 1 0 0 0"
           solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <general name="actuator1" joint="joint1" ctrllimited="true" ctrlrange="-2.8973 2.8973"
             forcelimited="true" forcerange="-87 87"
             gainprm="4500" biastype="affine" biasprm="0 -4500 -100"/>
    <general name="actuator2" joint="joint2" ctrllimited="true" ctrlrange="-1.7628 1.7628"
             forcelimited="true" forcerange="-87 87"
             gainprm="4500" biastype="affine" biasprm="0 -4500 -100"/>
    <general name="actuator3" joint="joint3" ctrllimited="true" ctrlrange="-2.8973 2.8973"
             forcelimited="true" forcerange="-87 87"
             gainprm="3500" biastype="affine" biasprm="0 -3500 -100"/>
    <general name="actuator4" joint="joint4" ctrllimited="true" ctrlrange="-3.0718 -0.0698"
             forcelimited="true" forcerange="-87 87"
             gainprm="3500" biastype="affine" biasprm="0 -3500 -100"/>
    <general name="actuator5" joint="joint5" ctrllimited="true" ctrlrange="-2.8973 2.8973"
             forcelimited="true" forcerange="-12 12"
             gainprm="2000" biastype="affine" biasprm="0 -2000 -20"/>
    <general name="actuator6" joint="joint6" ctrllimited="true" ctrlrange="-0.0175 3.7525"
             forcelimited="true" forcerange="-12 12"
             gainprm="2000" biastype="affine" biasprm="0 -2000 -20"/>
    <general name="actuator7" joint="joint7" ctrllimited="true" ctrlrange="-2.8973 2.8973"
             forcelimited="true" forcerange="-12 12"
             gainprm="2000" biastype="affine" biasprm="0 -2000 -20"/>
    <general name="gripper" tendon="split" ctrllimited="true" ctrlrange="0 0.08"
             forcelimited="true" forcerange="-20 20"
             gainprm="1000" biastype="affine" biasprm="0 -1000 0"/>
  </actuator>
</mujoco>
