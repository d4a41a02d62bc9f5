<mujoco model="afpsim_cell">
  <compiler angle="radian" />
  <option timestep="0.001" integrator="implicitfast" />
  <size nkey="1" />
  <statistic extent="3" center="0 0 1.2" />
  <visual>
    <global offwidth="1280" offheight="960" />
  </visual>
  <asset>
    <texture type="2d" colorspace="auto" name="grid" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.32 0.34 0.37" width="300" height="300" />
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05" />
    <mesh name="mandrel" content_type="model/stl" file="mandrel.stl" />
  </asset>
  <worldbody>
    <geom name="floor" size="5 4 0.05" type="plane" contype="0" conaffinity="0" material="floor" />
    <geom size="0.15 0.3 0.6" pos="-0.9858 0 0.6" type="box" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" density="0" />
    <geom size="0.15 0.3 0.6" pos="0.9858 0 0.6" type="box" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" density="0" />
    <geom size="2.4 0.08 0.08" pos="0 -1.5 3.1" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <geom size="0.1 0.1 1.55" pos="-2.4 -1.5 1.55" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <geom size="0.1 0.1 1.55" pos="2.4 -1.5 1.55" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <geom size="2.4 0.08 0.08" pos="0 1.5 3.1" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <geom size="0.1 0.1 1.55" pos="-2.4 1.5 1.55" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <geom size="0.1 0.1 1.55" pos="2.4 1.5 1.55" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" density="0" />
    <light name="key" pos="1.5 -2 5.2" dir="-0.268328 0.357771 -0.894427" />
    <body name="mandrel" pos="0.0 0.0 1.2" quat="1.0 0.0 0.0 0.0">
      <joint name="mandrel" range="-3.141592653589793 3.141592653589793" armature="2" axis="1 0 0" limited="true" />
      <geom name="mandrel_visual" pos="-4.02456e-16 -3.83812e-22 1.66533e-16" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" rgba="0.55 0.7 0.85 1" mass="150" mesh="mandrel" />
      <geom size="0.06 0.075" pos="-0.7608 0 0" quat="0.707107 0 0.707107 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" density="0" />
      <geom size="0.06 0.075" pos="0.7608 0 0" quat="0.707107 0 -0.707107 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" density="0" />
    </body>
    <body name="gantry_base" pos="0.0 0.0 1.2" quat="0.0 0.7071067811865475 0.0 0.7071067811865475">
      <body name="carriage" pos="0.0 -0.0 0.2" quat="1.0 0.0 0.0 0.0">
        <joint name="x" type="slide" range="-1.5 1.5" armature="50" limited="true" />
        <geom size="0.12 1.6 0.12" pos="1.9 0 0.1" quat="0 0.707107 0 0.707107" type="box" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" mass="400" />
        <body name="cross_slide" quat="0.5 0.5 0.5 -0.5" pos="0.0 -0.0 0.0">
          <joint name="y" type="slide" range="-1.1 1.1" armature="30" limited="true" />
          <geom size="0.18 0.2 0.2" pos="0.1 1.85 0" quat="0 0 0.707107 0.707107" type="box" contype="0" conaffinity="0" rgba="0.95 0.55 0.1 1" mass="200" />
          <body name="ram" pos="0.2 1.1 -6.735557395310444e-17" quat="0.7071067811865475 0.7071067811865475 0.0 0.0">
            <joint name="z" type="slide" range="-1.0 1.0" armature="20" limited="true" />
            <geom size="0.08 0.08 0.85" pos="0 0 -0.85" quat="0 0 1 0" type="box" contype="0" conaffinity="0" rgba="0.95 0.55 0.1 1" mass="120" />
            <body name="wrist1_link" pos="0.0 -0.0 0.3" quat="1.0 0.0 0.0 0.0">
              <joint name="wrist1" range="-1.5707963267948966 1.5707963267948966" armature="1" limited="true" />
              <geom size="0.08 0.125" pos="0 0 -0.175" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" mass="25" />
              <body name="wrist2_link" quat="0.7071067811865475 0.7071067811865475 0.0 0.0" pos="0.0 -0.0 0.0">
                <joint name="wrist2" range="-1.9198621771937625 1.9198621771937625" armature="1" limited="true" />
                <geom size="0.075 0.09" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" mass="20" />
                <body name="wrist3_link" quat="0.7071067811865475 -0.7071067811865475 0.0 0.0" pos="0.0 0.0 0.0">
                  <joint name="wrist3" range="-4.537856055185257 4.537856055185257" armature="0.5" limited="true" />
                  <geom size="0.06 0.06" pos="0 0 0.06" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.62 0.64 0.68 1" mass="10" />
                  <body name="head" pos="0.34641016151377546 0.0 0.20000000000000007" quat="0.8493849684870416 -0.09754516100806415 0.4903926402016152 -0.1689531748984537">
                    <geom size="0.045 0.12" pos="0 0 -0.28" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.95 0.55 0.1 1" mass="17.5" />
                    <geom size="0.07 0.0454 0.05" pos="0 0 -0.11" type="box" contype="0" conaffinity="0" rgba="0.2 0.22 0.25 1" mass="17.5" />
                    <geom name="roller" size="0.03 0.0254" pos="0 0 -0.03" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.15 0.15 0.15 1" density="0" />
                    <site name="tcp" size="0.01" rgba="1 0.1 0.1 1" pos="0.0 0.0 0.0" quat="1.0 0.0 0.0 0.0" />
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
    <general name="mandrel" joint="mandrel" ctrlrange="-3.141592653589793 3.141592653589793" ctrllimited="true" input="pos" biastype="affine" gainprm="20000" biasprm="0 -20000 -835.15" />
    <general name="x" joint="x" ctrlrange="-1.5 1.5" ctrllimited="true" input="pos" biastype="affine" gainprm="800000" biasprm="0 -800000 -52268.3" />
    <general name="y" joint="y" ctrlrange="-1.1 1.1" ctrllimited="true" input="pos" biastype="affine" gainprm="400000" biasprm="0 -400000 -25865.5" />
    <general name="z" joint="z" ctrlrange="-1.0 1.0" ctrllimited="true" input="pos" biastype="affine" gainprm="300000" biasprm="0 -300000 -16133.7" />
    <general name="wrist1" joint="wrist1" ctrlrange="-1.5707963267948966 1.5707963267948966" ctrllimited="true" input="pos" biastype="affine" gainprm="20000" biasprm="0 -20000 -349.336" />
    <general name="wrist2" joint="wrist2" ctrlrange="-1.9198621771937625 1.9198621771937625" ctrllimited="true" input="pos" biastype="affine" gainprm="20000" biasprm="0 -20000 -471.79" />
    <general name="wrist3" joint="wrist3" ctrlrange="-4.537856055185257 4.537856055185257" ctrllimited="true" input="pos" biastype="affine" gainprm="10000" biasprm="0 -10000 -211.66" />
  </actuator>
  <keyframe>
    <key name="home" />
  </keyframe>
</mujoco>
