"""The service's work behind the routers: ingesting objects, task functions, grasp-request input."""
