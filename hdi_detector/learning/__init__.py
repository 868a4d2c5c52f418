"""Training, the hyperparameter search and evaluation for HDI detection (the network and its artifact format
are ``hdi_detector.artifact``; ``learning.artifact`` is the ``export-npz`` command)."""
