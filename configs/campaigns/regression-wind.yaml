# The regression campaign's scenarios (same pads, starts and spheres) in a 3 m/s wind from a random direction
# with 1 m/s gusts: offboard campaign configs/campaigns/regression-wind.yaml --out out/regression-wind
extends: regression.yaml
name: regression-wind
generate:
  wind:
    speed_m_s: 3.0
    direction_deg: {uniform: [0.0, 360.0]}
    gust_amplitude_m_s: 1.0
    gust_period_s: 4.0
