# The scene encoder with route-marked rules (SceneEncoderParams.route_rules): scene_encoder.yaml,
# and a stop line that governs a route lanelet carries on_route and route_order like the lanelet.
# A model records the configuration it was trained with; a node refuses a model whose
# configuration differs from the one it encodes with.
/**:
  ros__parameters:
    history_steps: 5          # -, agent samples ending now [1, 50]
    history_step: 0.5         # s, between samples [0.05, 2.0]  -> the last 2 s, now included
    radius: 60.0              # m, agents and map elements farther away are left out [5, 500]
    max_agents: 32            # -, rows, the ego included [1, 512]
    max_polylines: 64         # -, map rows [1, 2048]
    points_per_polyline: 10   # -, [2, 100]
    polyline_length: 20.0     # m, longer lines are cut into pieces [1, 200]
    route_order_scale: 0.1    # -, route_order per route lanelet ahead [0, 1]
    speed_scale: 0.1          # s/m, speed_limit attribute per m/s [0, 1]
    behind_weight: 2.0        # -, a polyline's distance behind the ego counts this many times when choosing [1, 10]
    route_rules: true         # -, stop lines of route lanelets marked on the route too
