<!-- A point mass on a plane, driven by two motors (x and y forces): the small goal-reaching
     task reg's learning tests train on. Not a D4RL environment. -->
<mujoco model="pointmass">
  <compiler angle="radian"/>
  <option timestep="0.02" integrator="RK4"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" contype="0" conaffinity="0"/>
    <body name="point" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0" damping="2"/>
      <joint name="y" type="slide" axis="0 1 0" damping="2"/>
      <geom name="ball" type="sphere" size="0.05" mass="1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="fy" joint="y" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
