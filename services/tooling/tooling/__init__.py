"""langnav's tooling: the local launcher, the Python router, the access-control generator."""
