"""Bottom layer of the project: topic/service names, message <-> numpy conversions, bag reading and the
policy-file schema. Importing this package never imports rclpy (message modules are imported lazily)."""

__version__ = "0.1.0"
