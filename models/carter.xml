<!-- Nova Carter / Segway RMP Lite 220 geometry (the study's parameters and the RMP Lite 220 data
     sheet): chassis 0.730 x 0.499 x 0.280 m overall, 53 kg, two driven 0.14 m hub-motor
     wheels 0.413 m apart, a swivel castor front and rear. base_link is the chassis frame on the floor,
     between the wheels. Robot geoms are in group 2 so the robot's own LiDAR rays (groups 0-1) never
     see it; every robot geom collides with obstacles (a hit on any is a collision).
     Contacts: robot geoms have priority 1, so their friction, not the floor's, sets each contact.
     The actuators are the wheels' motor torques; processes/sim/motor.py is the drives' speed loop. -->
<mujoco model="carter">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.0016666666666666668" integrator="implicitfast"/>

  <default>
    <default class="carter">
      <geom group="2" contype="1" conaffinity="1"/>
      <default class="wheel">
        <!-- a thin ellipsoid, not a cylinder: one contact point, so turning on the spot does not
             scrub across the tread (a cylinder's several contacts across its width slipped ~12 % in
             rotation). Polyurethane tread on sealed concrete: sliding friction 0.6 (dry sealed
             concrete 0.5-0.8). No torsional friction (condim 3): MuJoCo's is a soft constraint
             that lets the robot creep in yaw in proportion to the scrub torque (5 % of an
             on-the-spot turn at 0.6 x 1 cm), where a tyre's scrub costs torque, not yaw.
             solref 0.004 s (2.4 physics steps): a stiff tread, as stiff as the step allows. An
             11-inch hub-motor wheel (the RMP Lite 220 sheet), ~4 kg with the motor inside, rim-heavy: magnets and tyre at ~0.1 m
             give J ~ 4 kg x (0.1 m)^2 = 0.04 kg m^2 about the axle; the solid ellipsoid has 0.031,
             the joint's armature adds the rest -->
        <geom type="ellipsoid" size="0.14 0.03 0.14" friction="0.6 0 0" condim="3" priority="1"
              solref="0.004 1" mass="4" rgba="0.1 0.1 0.1 1"/>
        <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.009"/>
      </default>
      <default class="caster">
        <!-- a swivel castor as a sphere that does not turn: it slides rather than rolls, so its
             sliding friction is the castor's rolling resistance (0.03: polyurethane castors on
             concrete, 0.02-0.035), in whatever direction it is pushed (a swivel castor trails into
             its direction of travel); torsional 0.002 m, the swivel's scrub when the robot turns on
             the spot (~2/3 x 0.6 x a 5 mm patch radius) -->
        <geom type="sphere" size="0.04" friction="0.03 0.002 0" condim="4" priority="1" solref="0.004 1" mass="1.5"
              rgba="0.3 0.3 0.3 1"/>
        <!-- its suspension, sliding up into the chassis: 4 mm of travel (the RMP Lite 220 sheet's
             rear suspension travel), a 26 kN/m spring that the floor compresses 2 mm with the wheels
             on the floor (52 N; with the 1.5 kg castor assembly's weight each castor carries ~67 N,
             13 % of the empty robot: the drive wheels carry the rest, and all of a payload, for
             traction), damped to settle the chassis' pitch within a few cycles (pitch mode ~6 Hz,
             damping ratio ~0.5) -->
        <joint type="slide" axis="0 0 1" range="0 0.004" stiffness="26000" springref="0" damping="600"/>
      </default>
      <default class="mount">
        <geom mass="0" rgba="0.2 0.2 0.25 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0" childclass="carter">
      <freejoint name="root"/>
      <!-- from 0.069 m ground clearance up to the 0.280 m top -->
      <geom name="chassis" type="box" size="0.365 0.2495 0.1055" pos="0 0 0.1745" mass="42"
            rgba="0.85 0.55 0.1 1"/>
      <!-- each castor hangs 2 mm below the floor at the spring's free length (joint at 0) -->
      <body name="caster_front" pos="0.28 0 0.038">
        <joint name="caster_front" class="caster"/>
        <geom name="caster_front" class="caster"/>
      </body>
      <body name="caster_rear" pos="-0.28 0 0.038">
        <joint name="caster_rear" class="caster"/>
        <geom name="caster_rear" class="caster"/>
      </body>
      <!-- the 2D LiDAR (an RPLIDAR-class puck, 8 cm across, 4 cm high) at its site -->
      <geom name="lidar" class="mount" type="cylinder" size="0.04 0.02" pos="0.30 0 0.20"/>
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
    <!-- each wheel's hub motor as a torque source; processes/sim/motor.py is its drive (the speed
         loop), processes/sim/mjcf.py sets the limit from RobotParams.motor_torque_limit_nm -->
    <motor name="wheel_left" joint="wheel_left" ctrlrange="-20 20"/>
    <motor name="wheel_right" joint="wheel_right" ctrlrange="-20 20"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
    <jointpos name="encoder_left" joint="wheel_left"/>
    <jointpos name="encoder_right" joint="wheel_right"/>
  </sensor>
</mujoco>
