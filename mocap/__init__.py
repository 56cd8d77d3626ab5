"""Motion capture: bridges from a lab's motion-capture system to rhtl's zenoh pose message
(:class:`rhtl.messages.MocapPose` on :func:`rhtl.keys.mocap_pose`)."""
