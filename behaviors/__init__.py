"""py_trees behaviours and the pick task's tree: receive the object location, orbit the
wrist camera, model the object, plan the grasp, drive the base, re-correct the grasp, grasp,
carry, place. Not yet written: this package will hold one behaviour per idea."""
