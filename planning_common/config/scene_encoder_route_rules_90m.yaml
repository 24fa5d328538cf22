# scene_encoder_route_rules.yaml with a 90 m radius instead of 60 m: an 8 s horizon at 8-11 m/s reaches
# 64-88 m, and the lines the 60 m encoder missed were 58-64 m from the rear axle (README, "A stop target").
/**:
  ros__parameters:
    history_steps: 5          # -, agent samples ending now [1, 50]
    history_step: 0.5         # s, between samples [0.05, 2.0]  -> the last 2 s, now included
    radius: 90.0              # m, agents and map elements farther away are left out [5, 500]
    max_agents: 32            # -, rows, the ego included [1, 512]
    max_polylines: 64         # -, map rows [1, 2048]
    points_per_polyline: 10   # -, [2, 100]
    polyline_length: 20.0     # m, longer lines are cut into pieces [1, 200]
    route_order_scale: 0.1    # -, route_order per route lanelet ahead [0, 1]
    speed_scale: 0.1          # s/m, speed_limit attribute per m/s [0, 1]
    behind_weight: 2.0        # -, a polyline's distance behind the ego counts this many times when choosing [1, 10]
    route_rules: true         # -, stop lines of route lanelets marked on the route too
