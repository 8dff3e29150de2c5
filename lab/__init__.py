"""The offline laboratory: training labels and evaluations made by driving the simulator, perception and
the planner in one process. Not a service: like `deploy/`, it may import every service's Python API."""
