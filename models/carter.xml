<!-- Nova Carter / Segway RMP Lite 220 geometry (study parameters, DESIGN.md):
     chassis 0.730 x 0.499 x 0.280 m overall, 53 kg, two driven 0.14 m wheels 0.413 m apart,
     frictionless front and rear casters. base_link is the chassis frame on the floor, between the
     wheels. Robot geoms are in group 2 so the robot's own LiDAR rays (groups 0-1) never see it. -->
<mujoco model="carter">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.0016666666666666668" integrator="implicitfast"/>

  <default>
    <default class="carter">
      <geom group="2" contype="1" conaffinity="1"/>
      <default class="wheel">
        <!-- a thin ellipsoid, not a cylinder: one contact point, so turning on the spot does not
             scrub (a cylinder's several contacts across its width slipped ~12 % in rotation) -->
        <geom type="ellipsoid" size="0.14 0.03 0.14" friction="1.2 0.01 0.001" mass="1.5"
              rgba="0.1 0.1 0.1 1"/>
        <joint type="hinge" axis="0 1 0" damping="0.05"/>
      </default>
      <default class="caster">
        <geom type="sphere" size="0.04" friction="0 0 0" condim="1" priority="1" mass="0.5"
              rgba="0.3 0.3 0.3 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0" childclass="carter">
      <freejoint name="root"/>
      <!-- from 0.069 m ground clearance up to the 0.280 m top -->
      <geom name="chassis" type="box" size="0.365 0.2495 0.1055" pos="0 0 0.1745" mass="49"
            rgba="0.85 0.55 0.1 1"/>
      <geom name="caster_front" class="caster" pos="0.28 0 0.042"/>
      <geom name="caster_rear" class="caster" pos="-0.28 0 0.042"/>
      <site name="imu" pos="0 0 0.1745" size="0.01"/>
      <site name="lidar" pos="0.30 0 0.20" size="0.02"/>
      <camera name="front" pos="0.37 0 0.25" xyaxes="0 -1 0 0 0 1" fovy="70"/>
      <body name="wheel_left" pos="0 0.2065 0.14">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel"/>
      </body>
      <body name="wheel_right" pos="0 -0.2065 0.14">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="40" ctrlrange="-25 25" forcerange="-60 60"/>
    <velocity name="wheel_right" joint="wheel_right" kv="40" ctrlrange="-25 25" forcerange="-60 60"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
    <jointpos name="encoder_left" joint="wheel_left"/>
    <jointpos name="encoder_right" joint="wheel_right"/>
  </sensor>
</mujoco>
