"""World backends: ``push_model`` (height maps), ``sim`` (Taichi PBD), ``hardware`` (see hardware/)."""
