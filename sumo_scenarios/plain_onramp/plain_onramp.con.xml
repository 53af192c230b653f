<?xml version="1.0" encoding="UTF-8"?>
<connections>
    <connection from="main" to="accel" fromLane="0" toLane="1"/>
    <connection from="main" to="accel" fromLane="1" toLane="2"/>
    <connection from="ramp" to="accel" fromLane="0" toLane="0"/>
    <connection from="accel" to="down" fromLane="1" toLane="0"/>
    <connection from="accel" to="down" fromLane="2" toLane="1"/>
</connections>
