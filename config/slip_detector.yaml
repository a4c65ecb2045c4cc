# ROS 2 parameters of the lsn_ros slip_detector node, with their defaults.
# Generated from lsn_ros.nodes.slip_detector.PARAMS and lsn_ros.nodes.common.COMMON_PARAMS by
# scripts/make_config.py: do not edit here, copy the file and change what you need:
#   ros2 run lsn_ros slip_detector --ros-args --params-file my_slip_detector.yaml
#   lsn-ros run slip_detector --ros-args --params-file my_slip_detector.yaml
# /**/ matches any namespace. QoS of a topic can be overridden here too, as
# qos_overrides.<topic>.<subscription|publisher>.<policy> (see README "QoS").
/**/slip_detector:
  ros__parameters:
    # input message: PointCloud2 event packets on "tactile/events" or dense
    # Float32MultiArray frames on "tactile/frames" turned into events by send-on-
    # delta (one of: events, frames; read-only: set at start)
    input_type: 'events'
    # send-on-delta threshold for dense frames: an event fires when a taxel moved by
    # more than this since its last event (range [1e-09, 1e+09]; read-only: set at
    # start)
    frame_delta: 0.05
    # input subscription reliability. False (default): BEST_EFFORT, which connects
    # to BEST_EFFORT (REP 2003 sensor-data) and RELIABLE publishers alike; True:
    # RELIABLE, which gets nothing from a BEST_EFFORT driver.
    # qos_overrides.<topic>.subscription.* parameters override it (read-only: set at
    # start)
    input_reliable: false
    # take input messages on a thread of their own, which waits on the input
    # subscription alone (lsn_ros.nodes.pump); False: the executor takes them,
    # rebuilding its wait set over all the node's entities for each (read-only: set
    # at start)
    input_thread: true
    # input subscription history depth (KEEP_LAST messages): 1000 absorbs a 1 s
    # stall at 1 kHz packets; samples DDS overwrites anyway are counted as
    # packets_lost_before_node (range [1, 100000]; read-only: set at start)
    input_depth: 1000
    # a packet whose stream time (stamp + event offsets) lies more than this ahead
    # of the stream (beyond the wall time since the last packet and the usual span
    # of the packets its publisher skipped just before it, by sequence numbers), or
    # wholly behind it beyond the lag, is held: rejected as bad_stamp when the
    # stream goes on, or, after clock_jump_packets consistent packets at the new
    # time, the stream re-anchors there (clock_jumps, WARN) (range [0.001, 1e+06];
    # read-only: set at start)
    max_stamp_jump_s: 1.0
    # consistent packets at a new stream time that confirm a sensor clock jump (see
    # max_stamp_jump_s) (range [1, 10000]; read-only: set at start)
    clock_jump_packets: 5
    # decide in the subscription callback when nothing is queued and the executor is
    # not behind (no thread hand-off on the fast path); bursts still go through the
    # bounded queue and the worker thread. False: every packet through the queue
    # (always so for the classifier in grasp_mode:=topic, whose grasp_active must
    # stay in order with the packets) (read-only: set at start)
    inline_decisions: true
    # decide inline only while the executor takes each packet at most this long
    # after DDS received it; further behind, packets go through the queue, where the
    # worker decides them in batches (range [0, 10]; read-only: set at start)
    inline_max_behind_s: 0.005
    # multi-finger sensors: the header.frame_id of each finger's packets (per-finger
    # taxels), in finger order; packets of any other frame than these and "tactile"
    # (global locations) are invalid (unknown_frame). Left at this default, the
    # layout's frame_ids are used (NeuTouch: finger0, finger1). A 1-finger sensor
    # ignores frame ids (read-only: set at start)
    finger_frames: ['finger0', 'finger1']
    # multi-finger sensors: the header.frame_id(s) whose packets carry global taxel
    # indices 0..L-1 (all fingers in one packet, e.g. a driver publishing in its TF
    # frame tactile_sensor_link); the same as lsn-ros train --global-frames. Left at
    # this default, the layout's global_frames are used (the checkpoint's, i.e.
    # those it was trained with; else tactile) (read-only: set at start)
    global_frames: ['tactile']
    # bounded input queue: packets waiting for the engine; when full the oldest is
    # dropped and counted (range [1, 1e+06]; read-only: set at start)
    max_queue_packets: 2000
    # largest input packet taken, in serialized bytes (an event costs 8 B on the
    # wire: 4 MiB is about 520 000 events); a larger one is received and refused
    # unread, counted as invalid.oversized, so one huge packet cannot stall the
    # decisions or hold memory in the queue (range [1024, 2.14748e+09]; read-only:
    # set at start)
    max_packet_bytes: 4194304
    # period of the /diagnostics status (range [0.05, 3600]; read-only: set at
    # start)
    diagnostics_period_s: 1.0
    # shut down cleanly after this many seconds (0 = run until Ctrl-C); for smoke
    # tests and scripted runs (range [0, 1e+09]; read-only: set at start)
    exit_after_s: 0.0
    # torch intra-op threads for the model (1 is fastest for one small model on a
    # shared CPU) (range [1, 256]; read-only: set at start)
    num_threads: 1
    # no input packet for this long while a grasp window is open or the slip alarm
    # is ON makes /diagnostics WARN "no input" (the window stays open, the alarm is
    # held, neither is turned off by wall-clock silence) (range [0.01, 3600]; can
    # change at runtime)
    stale_after_s: 1.0
    # /diagnostics hardware_id; empty = the header.frame_id of the first input
    # packet (the node name until one arrived) (read-only: set at start)
    hardware_id: ''
    # header.frame_id of the stamped outputs (slip_onset, final_class_stamped);
    # empty = the header.frame_id of the first input packet (read-only: set at
    # start)
    output_frame_id: ''
    # slip checkpoint (.pt); empty = the shipped default models/slip.pt (read-only:
    # set at start)
    checkpoint: ''
    # configured sensor: 1 finger (39 taxels) or 2 (78); 0 = take the checkpoint's
    # layout. A checkpoint that does not fit refuses to start (range [0, 2]; read-
    # only: set at start)
    sensor_fingers: 0
    # configured sensor layout: a built-in name (neutouch, neutouch2, grid-<R>x<C>)
    # or a layout YAML file (taxels, fingers, coordinates, frame_ids); empty = the
    # checkpoint's layout. One that differs from the checkpoint's (taxels, fingers,
    # coordinates) refuses to start; its frame_ids name the fingers' packets (read-
    # only: set at start)
    layout: ''
    # expected bin duration (s); 0 = the checkpoint's (range [0, 10]; read-only: set
    # at start)
    bin_duration_s: 0.0
    # how late (s) a packet may arrive after its bin ended (fingers publish separate
    # packets); -1 = automatic: for multi-finger sensors 0.01 or one bin, whichever
    # is longer, else 0 (range [-1, 10]; read-only: set at start)
    lag_s: -1.0
    # sliding window length in bins; must equal the checkpoint's T (0 = take it from
    # the checkpoint, 150 for the default model) (range [0, 100000]; read-only: set
    # at start)
    window_bins: 0
    # "stream": two staggered bin-by-bin streamers, decision cost = one bin
    # (timestep-wise inference, time-weighted output); "window": the model re-runs
    # on the last window_bins bins at every decision (exact, slower) (one of:
    # stream, window; read-only: set at start)
    decision: 'stream'
    # one decision every this many bins (range [1, 100000]; can change at runtime)
    stride: 10
    # slip probability at or above which a decision votes for alarm ON (range [0,
    # 1]; can change at runtime)
    on_threshold: 0.6
    # slip probability at or below which a decision votes for alarm OFF (must be <=
    # on_threshold) (range [0, 1]; can change at runtime)
    off_threshold: 0.4
    # consecutive votes needed to change the alarm (policy "debounce"); consecutive
    # OFF votes that clear it (both policies) (range [1, 1000]; can change at
    # runtime)
    debounce: 2
    # "debounce": debounce votes at or above on_threshold raise the alarm; "cusum":
    # evidence accumulation, the clipped log-odds of the decisions minus cusum_drift
    # summed (never below 0) until cusum_threshold (one of: debounce, cusum; can
    # change at runtime)
    policy: 'debounce'
    # policy "cusum": log-odds a decision must exceed to add evidence (0 = even
    # odds) (range [-10, 10]; can change at runtime)
    cusum_drift: 0.0
    # policy "cusum": evidence (nats) that raises the alarm (range [0.01, 1000]; can
    # change at runtime)
    cusum_threshold: 4.0
    # "checkpoint": the decision policy the checkpoint records (decision, stride,
    # policy and thresholds picked on validation by scripts/train_slip_early.py)
    # when it records one and all of decision, stride, policy, on_threshold,
    # off_threshold, debounce, cusum_drift and cusum_threshold are at their defaults
    # (setting one, at start or at run time, hands the policy to the parameters);
    # "parameters": always those parameters (one of: checkpoint, parameters; read-
    # only: set at start)
    operating_point: 'checkpoint'
    # republish the current alarm state this often (range [0.01, 3600]; can change
    # at runtime)
    heartbeat_s: 0.5
    # the checkpoint class that means slip (empty = "slip" or "rotate", whichever
    # the checkpoint has) (read-only: set at start)
    slip_class: ''
    # a packet whose events start this long (sensor time) after the stream's last
    # bin restarts the window and turns the alarm off: the sensor sensed nothing in
    # between. The first packet after input silence this long (wall clock, the node
    # awake) starts a new stream as on a fresh node unless its stamp continues the
    # stream (not behind it, at most this long past it: a delayed packet). Wall-
    # clock silence alone never turns the alarm off (range [0.001, 3600]; read-only:
    # set at start)
    quiet_reset_s: 0.2
