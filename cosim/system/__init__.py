"""A scenario as a system of FMUs: components, connections, contact law, the joint static start."""
