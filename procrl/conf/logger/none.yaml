# No TensorBoard events (metrics.json and the controller are still written).
tensorboard: false
