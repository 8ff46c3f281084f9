# Actuators Control tuned for the sim's motor model (kamanbare_sim/motor.py: 150:1 gearmotor,
# back-EMF braking). Step response of a 0.3 rad hip step on flat ground: see the package README.
/**:
  ros__parameters:
    hip.kp: 15.0
    hip.ki: 8.0
    hip.kd: 0.3
    hip.i_limit: 0.3
    elevation.kp: 15.0
    elevation.ki: 8.0
    elevation.kd: 0.3
    elevation.i_limit: 0.3
    knee.kp: 15.0
    knee.ki: 8.0
    knee.kd: 0.3
    knee.i_limit: 0.3
    claw.kp: 4.0
    claw.ki: 0.0
    claw.kd: 0.02
    claw.i_limit: 0.0
    watchdog_timeout: 0.25
    vel_filter: 0.01
    tracking_warn: 0.15
