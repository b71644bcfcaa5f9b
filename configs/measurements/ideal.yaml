# Default noise of the `ideal` measurement source (the paper's section 5 model) when a scenario has no
# `noise:` section. Keys as in a scenario's noise section (sitl_mock/scenario.py: MeasurementNoise).
bearing_deg: 1.0            # target bearing, 1 sigma per tangent axis
w_relative: 0.05            # w = v/h, 1 sigma relative to |w|
w_floor_1_s: 0.002          # plus this absolute floor (flow resolution)
divergence_relative: 0.05   # d_dot/d of each obstacle
obstacle_bearing_deg: 1.0
field_of_view_deg: null     # spherical camera, as the paper assumes
seed: 0
