# The stack on the vehicle PC: one container per node (docker/Dockerfile, docker/images.yaml).
#
#   docker-compose -f docker/compose.yaml up -d                      # the five nodes
#   docker-compose -f docker/compose.yaml --profile bench up -d      # + simulator and recorder (bench tests)
#
# Settings come from the environment (or an .env file beside this one); the defaults in ${...:-...}
# are those of a bench test on one machine:
#   ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE (LOCALHOST: DDS stays on this host), RMW_IMPLEMENTATION
#   HPLAN_MAP           a shipped map name, or /etc/hplan/maps/<file>.osm from HPLAN_MAPS_DIR
#   HPLAN_USE_SIM_TIME  true against the simulator's /clock; false on the car
#   HPLAN_CONFIG_DIR    the folder holding <node>.yaml parameter files (default: the shipped ones)
#   HPLAN_MODELS_DIR, HPLAN_MODEL_NAME   the model folders, and the one the planner loads
#   HPLAN_CAN_INTERFACE, HPLAN_CAN_CHANNEL   the vehicle bus (below)
#   HPLAN_IMAGE_TAG     the images' tag (default latest)
#   HPLAN_SCENARIO, HPLAN_RECORDING   bench: the simulator's scenario, the name of the drive's recording
#   HPLAN_LOCKSTEP, HPLAN_SIM_LOCKSTEP, HPLAN_SIM_REALTIME   bench: lock-step (true, lockstep, 0) or real
#                       time (false, no-lockstep, 1); see the simulator service
#
# DDS between containers: every container shares the host's network (network_mode: host) and one
# IPC namespace, that of the small `ipc` service, with its /dev/shm. With the discovery range
# LOCALHOST, Jazzy's rmw_fastrtps always uses Fast DDS's shared-memory transport between
# participants on one host (measured: a profile that turns it off is not applied in that mode), and
# containers on the host network look like one host to Fast DDS. Without a shared /dev/shm they
# would discover each other over UDP and then hand data through segments the others cannot see.
# Sharing one IPC namespace among the stack's containers -- not the host's -- keeps the stack's
# memory apart from everything else on the PC; a node that restarts joins the same namespace again.
# (docker/fastdds_localhost_udp.xml is the alternative where IPC cannot be shared: UDP on the
# loopback only, with the discovery range SUBNET, which that profile then confines to loopback.)
#
# CAN: the controller talks to the vehicle over SocketCAN on the car: with network_mode: host the
# container sees the host's can0 (SocketCAN interfaces belong to the network namespace), so set
# HPLAN_CAN_INTERFACE=socketcan and HPLAN_CAN_CHANNEL=can0; nothing else is needed (no device or
# privilege: raw CAN sockets need no capability). On a bench without a CAN bus, python-can's
# udp_multicast with hop_limit 0 carries the frames between the controller and the simulator, on
# this host only (the default here).

version: "3.9"

x-node: &node
  network_mode: host
  ipc: "service:ipc"
  depends_on: [ipc]
  read_only: true
  tmpfs:
    - /run/hplan:size=1m,uid=10001,gid=10001   # the liveness heartbeat
    - /var/log/hplan:size=64m,uid=10001,gid=10001   # ROS_LOG_DIR
    - /tmp:size=64m   # Python's tempfile, CasADi, the ROS domain lock files
  restart: unless-stopped
  stop_grace_period: 10s
  logging:
    driver: json-file
    options: {max-size: "10m", max-file: "5"}

x-ros-environment: &ros-environment
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  ROS_AUTOMATIC_DISCOVERY_RANGE: ${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
  RMW_IMPLEMENTATION: ${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
  HPLAN_MAP: ${HPLAN_MAP:-test_track}
  HPLAN_USE_SIM_TIME: ${HPLAN_USE_SIM_TIME:-false}
  HPLAN_LOCKSTEP: ${HPLAN_LOCKSTEP:-false}

services:
  # Holds the stack's IPC namespace and /dev/shm (see above); it does nothing else.
  ipc:
    image: hplan/safety-fallback:${HPLAN_IMAGE_TAG:-latest}
    entrypoint: ["sleep", "infinity"]
    ipc: shareable
    shm_size: "256m"
    network_mode: none
    read_only: true
    restart: unless-stopped
    healthcheck: {disable: true}
    logging:
      driver: json-file
      options: {max-size: "1m", max-file: "2"}

  behavior-planner:
    <<: *node
    image: hplan/behavior-planner:${HPLAN_IMAGE_TAG:-latest}
    environment:
      <<: *ros-environment
      HPLAN_PARAMS_FILE: /etc/hplan/params.yaml
      HPLAN_MODEL: /etc/hplan/models/${HPLAN_MODEL_NAME:-transfer-3-all-sim}
    volumes:
      - ${HPLAN_CONFIG_DIR:-../behavior_planner_node/config}/params.yaml:/etc/hplan/params.yaml:ro
      - ${HPLAN_MODELS_DIR:-../models}:/etc/hplan/models:ro
      - ${HPLAN_MAPS_DIR:-../planning_common/maps/data}:/etc/hplan/maps:ro

  trajectory-supervision:
    <<: *node
    image: hplan/trajectory-supervision:${HPLAN_IMAGE_TAG:-latest}
    environment:
      <<: *ros-environment
      HPLAN_LOCKSTEP_AFTER: /behavior_planner,/safety_fallback
      HPLAN_PARAMS_FILE: /etc/hplan/params.yaml
    volumes:
      - ${HPLAN_CONFIG_DIR:-../trajectory_supervision_node/config}/params.yaml:/etc/hplan/params.yaml:ro
      - ${HPLAN_MAPS_DIR:-../planning_common/maps/data}:/etc/hplan/maps:ro

  safety-fallback:
    <<: *node
    image: hplan/safety-fallback:${HPLAN_IMAGE_TAG:-latest}
    environment:
      <<: *ros-environment
      HPLAN_LOCKSTEP_AFTER: /behavior_planner
      HPLAN_PARAMS_FILE: /etc/hplan/params.yaml
    volumes:
      - ${HPLAN_CONFIG_DIR:-../safety_fallback_node/config}/params.yaml:/etc/hplan/params.yaml:ro
      - ${HPLAN_MAPS_DIR:-../planning_common/maps/data}:/etc/hplan/maps:ro

  trajectory-switch:
    <<: *node
    image: hplan/trajectory-switch:${HPLAN_IMAGE_TAG:-latest}
    environment:
      <<: *ros-environment
      HPLAN_LOCKSTEP_AFTER: /behavior_planner,/safety_fallback,/trajectory_supervision
      HPLAN_PARAMS_FILE: /etc/hplan/params.yaml
    # The fallback events (training data) go to a volume that outlives the container.
    command: ["-p", "events.folder:=/var/lib/hplan/events"]
    volumes:
      - ${HPLAN_CONFIG_DIR:-../trajectory_switch_node/config}/params.yaml:/etc/hplan/params.yaml:ro
      - ${HPLAN_MAPS_DIR:-../planning_common/maps/data}:/etc/hplan/maps:ro
      - switch-events:/var/lib/hplan/events

  ackermann-controller:
    <<: *node
    image: hplan/ackermann-controller:${HPLAN_IMAGE_TAG:-latest}
    environment:
      <<: *ros-environment
      HPLAN_LOCKSTEP_AFTER: /behavior_planner,/safety_fallback,/trajectory_supervision,/trajectory_switch
      HPLAN_PARAMS_FILE: /etc/hplan/params.yaml
      HPLAN_CAN_INTERFACE: ${HPLAN_CAN_INTERFACE:-udp_multicast}
      HPLAN_CAN_CHANNEL: ${HPLAN_CAN_CHANNEL:-}
    volumes:
      - ${HPLAN_CONFIG_DIR:-../ackermann_controller_node/config}/params.yaml:/etc/hplan/params.yaml:ro

  # Bench tests only (--profile bench): the closed-loop simulator in real time, and a recorder of
  # every interface topic and of the CAN frames, both writing to the recordings volume.
  simulator:
    <<: *node
    profiles: [bench]
    image: hplan/simulator:${HPLAN_IMAGE_TAG:-latest}
    restart: "no"
    environment:
      <<: *ros-environment
      HPLAN_HEALTH_MAX_AGE: "5"
    # Lock-step by default (the nodes answer each step: the drive is the one every other engine gives);
    # HPLAN_SIM_LOCKSTEP=no-lockstep HPLAN_SIM_REALTIME=1 (and HPLAN_LOCKSTEP=false) drives in real time.
    command: ["sim", "${HPLAN_SCENARIO:-test_track_demo}", "--${HPLAN_SIM_LOCKSTEP:-lockstep}",
              "--realtime", "${HPLAN_SIM_REALTIME:-0}", "--startup-timeout", "120",
              "--participant", "/behavior_planner", "--participant", "/safety_fallback",
              "--participant", "/trajectory_supervision", "--participant", "/trajectory_switch",
              "--participant", "/ackermann_controller", "--can-sender", "/ackermann_controller",
              "--summary", "/var/lib/hplan/recordings/${HPLAN_RECORDING:-drive}-summary.json"]
    volumes:
      - recordings:/var/lib/hplan/recordings

  recorder:
    <<: *node
    profiles: [bench]
    image: hplan/recorder:${HPLAN_IMAGE_TAG:-latest}
    restart: "no"
    healthcheck: {disable: true}   # it publishes nothing; its bag is its output
    stop_grace_period: 30s         # SIGTERM: it finishes the bag
    environment:
      <<: *ros-environment
    command: ["record", "/var/lib/hplan/recordings/${HPLAN_RECORDING:-drive}",
              "--can-interface", "${HPLAN_CAN_INTERFACE:-udp_multicast}"]
    volumes:
      - recordings:/var/lib/hplan/recordings

volumes:
  switch-events:
  recordings:
