# Carrying the cup (qdrone_payload): hover, an MRFT identification run (started by calling
# sysid/start at about 1.5 s; 10 s of oscillation, the relay on the vehicle), G set on feature_node
# at about 12 s, then a 4 N pull at 17 s (after gripper_node's override grace) that hands the cup over.
name: payload_sysid_pull
platform: qdrone_payload
duration_s: 21.0
setpoints:
  - {t_s: 0.0, position_m: [0.0, 0.0, 1.0], yaw_rad: 0.0}
events:
  - {type: pull, t_s: 17.0, duration_s: 1.5, ramp_s: 0.2, magnitude_n: 4.0}
