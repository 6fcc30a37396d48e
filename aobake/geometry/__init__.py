"""Array geometry every layer may use: bounds of point sets, and calcAO's tap geometry."""
