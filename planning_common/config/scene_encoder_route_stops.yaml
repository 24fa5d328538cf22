# scene_encoder_route_rules.yaml, and the route's stop lines ahead kept up to 120 m and in the first map
# rows (route_stop_radius): an 8 s horizon at 13.9 m/s reaches 111 m, and of the 60 m encoder's red-light
# crossings the lines were out of view -- 58-62 m from the rear axle, or 55-58 m in a street whose 64 rows
# filled up nearer (README, "The light rule"). Everything else is seen as before, up to 60 m.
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
    route_stop_radius: 120.0  # m, the route's stop lines ahead kept up to this far, first among the rows [0, 500]
