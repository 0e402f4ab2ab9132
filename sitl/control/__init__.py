"""The built-in flight stack: estimator, cascaded controller, modes, for the standalone vehicle."""
