<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="main" from="A" to="B" numLanes="2" speed="22.22" priority="3" width="3.5"/>
    <edge id="ramp" from="R" to="B" numLanes="1" speed="16.67" priority="1" width="3.5"/>
    <edge id="accel" from="B" to="C" numLanes="3" speed="22.22" priority="3" width="3.5"/>
    <edge id="down" from="C" to="D" numLanes="2" speed="22.22" priority="3" width="3.5"/>
</edges>
