"""langnav command line: requests, cancels, robots and history through the gateway."""
