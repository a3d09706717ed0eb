"""Stand-ins for the real robot that speak its real wire protocols (Katana KNI serial,
Pioneer ARCOS serial) and the rendered MuJoCo world, so the real drivers are what tests
exercise."""
