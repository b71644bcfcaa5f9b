# The regression campaign's scenarios (same pads, starts and spheres) on a vehicle whose hover thrust is
# 0.4-0.6 while the controller believes 0.5 (±20 %), with the client's in-flight hover-thrust estimation
# (offboard/hover.py, from the simulated IMU at 250 Hz):
#   offboard campaign configs/campaigns/regression-hover.yaml --out out/regression-hover
extends: regression.yaml
name: regression-hover
generate:
  vehicle_params:
    hover_thrust: {uniform: [0.4, 0.6]}
grid:
  assumed_hover_thrust: [0.5]
  estimate_hover: [true]
