"""Motion generation: key configurations (mink), paths (straight or OMPL), TOPP-RA timing."""
