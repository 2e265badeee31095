"""What the operator watches live: the web dashboard and the Foxglove stream (docs/dashboard.md)."""
