# The one vehicle description of the stack: a mid-size car. The OCP, the
# trajectory validator, the controller and the simulator all read this file.
#
# Frames: x forward, y left; the reference point is the rear-axle centre.
#
# Limits nest, every interval inside the next (checked by a test and by
# `hplan vehicle check`):
#   ocp  ⊆  validator  ⊆  controller  ⊆  simulator (actuator saturation)
# so that whatever the OCP plans the validator accepts, whatever the
# validator accepts the controller can command, and whatever the controller
# commands the actuators can deliver.
#
# Each limit is [low, high] in the unit given.
/**:
  ros__parameters:
    vehicle:
      dimensions:
        wheelbase: 2.8                  # m
        length: 4.8                     # m, bumper to bumper
        width: 1.85                     # m, without mirrors
        height: 1.5                     # m
        rear_axle_to_front_bumper: 3.8  # m
        rear_axle_to_rear_bumper: 1.0   # m
        track_width: 1.6                # m
        mass: 1650.0                    # kg, with driver
        understeer_gradient: 0.0025     # s^2/m (EG in kappa = tan(psi_dot (L + EG v^2) / v) / L)
      limits:
        ocp:                            # trajectory supervision (CasADi OCP bounds)
          velocity: [0.0, 20.8]         # m/s
          acceleration: [-4.5, 2.0]     # m/s^2
          # The authors' OCP allows -5 m/s^3; their controller limits jerk to
          # +-4 m/s^3. To nest, the OCP plans within what the controller can follow.
          jerk: [-4.0, 2.0]             # m/s^3
          steering_angle: [-0.54, 0.54] # rad
          steering_rate: [-0.73, 0.73]  # rad/s
          lateral_acceleration: [-3.0, 3.0]  # m/s^2
          curvature: [-0.2, 0.2]        # 1/m (tan(0.54)/2.8 = 0.214)
        validator:                      # trajectory_switch checks
          velocity: [0.0, 21.0]
          acceleration: [-4.5, 2.0]
          jerk: [-4.0, 3.0]
          steering_angle: [-0.55, 0.55]
          steering_rate: [-0.75, 0.75]
          lateral_acceleration: [-3.5, 3.5]
          curvature: [-0.21, 0.21]
        controller:                     # ackermann_controller output clamps
          velocity: [0.0, 22.0]
          acceleration: [-4.5, 2.0]
          jerk: [-4.0, 4.0]
          steering_angle: [-0.56, 0.56]
          steering_rate: [-0.8, 0.8]
          lateral_acceleration: [-4.0, 4.0]
          curvature: [-0.22, 0.22]
        simulator:                      # plant actuator saturation
          velocity: [0.0, 45.0]
          acceleration: [-9.0, 3.5]
          jerk: [-50.0, 50.0]
          steering_angle: [-0.60, 0.60]
          steering_rate: [-1.0, 1.0]
          lateral_acceleration: [-9.81, 9.81]
          curvature: [-0.25, 0.25]
