<!-- The rmi workcell for MuJoCo 2.2.2: a Franka Panda (panda.xml) mounted at
     the world origin on a table whose top surface is the plane z = 0, a front
     and a top-down camera, and N coloured blocks.

     This is the ONE template of every scene. The generator (src/scene)
     replaces the <include> by panda.xml's contents, and the two comment
     markers by the generated blocks and the `home` keyframe. Loaded as is,
     it is the workcell with no blocks.

     World frame: x away from the robot base across the table, y to the
     robot's left, z up; the table top is z = 0. -->
<mujoco model="rmi_workcell">
  <compiler angle="radian" balanceinertia="true"/>

  <!-- Euler with implicit joint damping: the servos' damping lives in the
       joints (see panda.xml). Elliptic cones and impratio let the fingers
       hold blocks by friction without slip. -->
  <option timestep="0.002" integrator="Euler" cone="elliptic" impratio="10"/>

  <size njmax="1500" nconmax="300"/>

  <!-- Rendering for a CPU (llvmpipe) renderer: no shadow maps, no
       multisampling; znear raised for depth precision (znear and zfar are
       fractions of the extent below: 0.1 m and 6 m). -->
  <statistic extent="2" center="0.35 0 0.1"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="1024" offheight="1024"/>
    <map znear="0.05" zfar="3"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>

  <default>
    <default class="block">
      <geom type="box" condim="4" friction="1 0.01 0.0001" mass="0.1" contype="1"
            conaffinity="3" group="2"/>
    </default>
    <default class="scenery">
      <geom contype="1" conaffinity="3" condim="3" friction="1 0.005 0.0001" group="0"/>
    </default>
  </default>

  <include file="panda.xml"/>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0.4 0 2" dir="0 0 -1"
           diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <geom name="floor" class="scenery" type="plane" pos="0 0 -0.75" size="3 3 0.1"
          rgba="0.3 0.32 0.35 1"/>

    <body name="table" pos="0.35 0 0">
      <geom name="table_top" class="scenery" type="box" pos="0 0 -0.02" size="0.55 0.6 0.02"
            rgba="0.62 0.6 0.57 1"/>
      <geom class="scenery" type="box" pos="0.5 0.55 -0.39" size="0.03 0.03 0.35"
            rgba="0.4 0.4 0.4 1"/>
      <geom class="scenery" type="box" pos="0.5 -0.55 -0.39" size="0.03 0.03 0.35"
            rgba="0.4 0.4 0.4 1"/>
      <geom class="scenery" type="box" pos="-0.5 0.55 -0.39" size="0.03 0.03 0.35"
            rgba="0.4 0.4 0.4 1"/>
      <geom class="scenery" type="box" pos="-0.5 -0.55 -0.39" size="0.03 0.03 0.35"
            rgba="0.4 0.4 0.4 1"/>
    </body>

    <!-- Front camera: beyond the far edge of the table, looking back at the
         robot (at the point 0.45 0 0.05), so the arm is behind the blocks and
         never hides them at rest; image right is +y. It frames the workspace
         (x 0.3..0.7, y -0.3..0.3) large, as the paper's cropped frames. -->
    <camera name="front" mode="fixed" pos="1.25 0 0.62" xyaxes="0 1 0 -0.5804 0 0.8146"
            fovy="45"/>
    <!-- Top-down camera: 2.5 m above the workspace centre with a narrow field
         of view (near-orthographic); image up is +x, image right is -y. It
         sees x 0.15..0.85, y -0.35..0.35 on the table: the whole workspace,
         and none of the arm at rest. -->
    <camera name="top" mode="fixed" pos="0.5 0 2.5" xyaxes="0 -1 0 1 0 0" fovy="16"/>

    <!-- @BLOCKS@ -->
  </worldbody>

  <!-- @KEYFRAME@ -->
</mujoco>
