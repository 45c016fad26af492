"""The ROS 2 contract between the sim node, the policy nodes and the recorder (docs/interfaces.md).

One home for what crosses ROS:

- `stamps`   (pure Python, no rclpy): stamps <-> control steps, frame ids <-> episodes, the
             (episode, step) key of reward/sim_state values; bounded, total parsers.
- `drops`    (pure Python): `DropLog`, counting dropped messages per kind and logging each kind
             once (and at each power of ten) so a flood cannot flood the log.
- `messages` (rclpy message types + numpy): builders and checked readers of every message.
- `qos`      (rclpy.qos only): the QoS profiles, each with its reason.
- `spin`     (rclpy): `spin_node`, the shared `main()` body, `make_executor` (the executor
             every node and the runner spin with: $ACT_RCLPY_EXECUTOR, default EventsExecutor)
             and `guard` for callbacks.
- `timing`   (pure Python): per-step timing probes, off unless $ACT_TIMING_DIR is set
             (scripts/bench_eval.py, docs/performance.md).

Importing this package imports nothing heavy: cores may use `contract.stamps` and
`contract.drops` without rclpy.
"""
