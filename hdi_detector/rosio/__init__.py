"""Byte-level ROS I/O: the layer below every other package that reads or writes ROS data.

- :mod:`~hdi_detector.rosio.cdr`: the one CDR layout engine (column decoding, pre-serialised templates);
- :mod:`~hdi_detector.rosio.mcap`: the fast MCAP reader (chunk CRCs checked);
- :mod:`~hdi_detector.rosio.bag`: the bag facade (typestore, writer, readers), the only importer of rosbags;
- :mod:`~hdi_detector.rosio.stamps`: seconds <-> ROS time stamps;
- :mod:`~hdi_detector.rosio.topics`: the live graph's topic table.

Nothing is imported here: ``stamps``, ``topics`` and ``cdr`` load without rosbags (the onboard nodes use
them), ``bag`` loads it.
"""
