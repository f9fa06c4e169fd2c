"""Task planner: fetch a part by moving D/2 towards it, positioning the hand, then grasping."""
