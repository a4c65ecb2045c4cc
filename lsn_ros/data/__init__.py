"""Everything between a tactile sensor's events and the SNN's spike tensors, offline.

- :mod:`.layout` — sensor layouts as data (NeuTouch: TactileSGNet coordinates).
- :mod:`.binning` — events → ``(L, C, T)`` spike tensors (VT-SNN rule), batch + streaming.
- :mod:`.bags` — rosbag2 event bags (sqlite3, mcap), the label convention, replay helpers.
- :mod:`.dataset` — ``BagDataset`` (cached binned windows) and stratified splits.
- :mod:`.convert` — ``lsn-ros convert``: TactileSGNet, VT-SNN ACES, tact.pt → bags.
- :mod:`.synth` — ``lsn-ros synth``: the synthetic NeuTouch-like sensor.
- :mod:`.fetch` — ``lsn-ros data``: public datasets fetched (sha256-checked) and found.

No rclpy here; message conversion lives in ``msg_adapters``.
"""
