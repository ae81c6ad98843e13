"""The robots of the toolkit: each module here defines ROBOT (see ``rprs.dynamics.robot``)."""
