"""What tools/dead_code.py must not report: used, though nothing of ours calls it by name (vulture's
whitelist form: each name as an attribute of ``_``, with why)."""

_ = object()

_.render  # FleetParallelEnv.render: PettingZoo's ParallelEnv API, called by a learner's code
_.collision  # RewardWeights.collision: a weight read by its term's name (fleet/envs/rewards.py)
_.milestone  # RewardWeights.milestone: likewise
_.losses  # VesselOutcome.losses: a figure of the summary's JSON (fleet run --json, fleet bag info)
_.uptime_s  # ProcessInfo.uptime_s: a field on the wire, shown by fleet ps
_.on_subscribe  # the foxglove SDK's ServerListener callbacks (fleet/view/server.py)
_.on_unsubscribe
_.on_playback_control_request
_.writeable  # numpy's array flags: an array made read-only
_.UNKNOWN  # foxglove.LogLevel's values, named in full beside those used (world/foxglove.py)
_.DEBUG
_.FATAL
