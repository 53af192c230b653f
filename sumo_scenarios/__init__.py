"""SUMO scenarios shipped with qlk-sumo and the Lanelet2-to-SUMO converter."""

__all__: list[str] = []
