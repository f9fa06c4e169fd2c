"""Grasp planning: an estimate and a gripper give a hand pose and a go / re-measure decision."""
