<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T15:19:09.967328+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="/work/wt14/sumo_scenarios/plain_onramp/plain_onramp.nod.xml"/>
        <edge-files value="/work/wt14/sumo_scenarios/plain_onramp/plain_onramp.edg.xml"/>
        <connection-files value="/work/wt14/sumo_scenarios/plain_onramp/plain_onramp.con.xml"/>
    </input>

    <output>
        <output-file value="/work/wt14/sumo_scenarios/plain_onramp/.plain_onramp.net.xml.tmp"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-500.00,-45.00,400.00,0.00" origBoundary="-500.00,-45.00,400.00,0.00" projParameter="!"/>

    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="19.45" length="34.66" width="3.50" shape="-48.15,-8.99 -42.76,-8.64 -34.60,-8.59 -24.55,-8.68 -13.50,-8.75"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="22.22" length="34.67" width="3.50" shape="-48.17,-5.25 -13.50,-5.25"/>
        <lane id=":B_1_1" index="1" speed="22.22" length="34.67" width="3.50" shape="-48.17,-1.75 -13.50,-1.75"/>
    </edge>
    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="22.22" length="8.00" width="3.50" shape="56.00,-5.25 64.00,-5.25"/>
        <lane id=":C_0_1" index="1" speed="22.22" length="8.00" width="3.50" shape="56.00,-1.75 64.00,-1.75"/>
    </edge>

    <edge id="accel" from="B" to="C" priority="3">
        <lane id="accel_0" index="0" speed="22.22" length="69.50" width="3.50" acceleration="1" shape="-13.50,-8.75 56.00,-8.75"/>
        <lane id="accel_1" index="1" speed="22.22" length="69.50" width="3.50" shape="-13.50,-5.25 56.00,-5.25"/>
        <lane id="accel_2" index="2" speed="22.22" length="69.50" width="3.50" shape="-13.50,-1.75 56.00,-1.75"/>
    </edge>
    <edge id="down" from="C" to="D" priority="3">
        <lane id="down_0" index="0" speed="22.22" length="336.00" width="3.50" shape="64.00,-5.25 400.00,-5.25"/>
        <lane id="down_1" index="1" speed="22.22" length="336.00" width="3.50" shape="64.00,-1.75 400.00,-1.75"/>
    </edge>
    <edge id="main" from="A" to="B" priority="3">
        <lane id="main_0" index="0" speed="22.22" length="451.83" width="3.50" shape="-500.00,-5.25 -48.17,-5.25"/>
        <lane id="main_1" index="1" speed="22.22" length="451.83" width="3.50" shape="-500.00,-1.75 -48.17,-1.75"/>
    </edge>
    <edge id="ramp" from="R" to="B" priority="1">
        <lane id="ramp_0" index="0" speed="16.67" length="254.41" width="3.50" shape="-299.74,-46.73 -48.15,-8.99"/>
    </edge>

    <junction id="A" type="dead_end" x="-500.00" y="0.00" incLanes="" intLanes="" shape="-500.00,0.00 -500.00,-7.00"/>
    <junction id="B" type="priority" x="0.00" y="0.00" incLanes="ramp_0 main_0 main_1" intLanes=":B_0_0 :B_1_0 :B_1_1" shape="-13.50,0.00 -13.50,-10.50 -20.84,-10.34 -26.28,-9.99 -30.77,-9.65 -35.24,-9.53 -40.63,-9.82 -47.89,-10.72 -48.41,-7.26 -48.17,-7.00 -48.17,0.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="C" type="priority" x="60.00" y="0.00" incLanes="accel_0 accel_1 accel_2" intLanes=":C_0_0 :C_0_1" shape="64.00,0.00 64.00,-7.00 60.96,-7.91 59.04,-9.59 57.81,-10.24 56.00,-10.50 56.00,0.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="D" type="dead_end" x="400.00" y="0.00" incLanes="down_0 down_1" intLanes="" shape="400.00,-7.00 400.00,0.00"/>
    <junction id="R" type="dead_end" x="-300.00" y="-45.00" incLanes="" intLanes="" shape="-300.00,-45.00 -299.48,-48.46"/>

    <connection from="accel" to="down" fromLane="1" toLane="0" via=":C_0_0" dir="s" state="M"/>
    <connection from="accel" to="down" fromLane="2" toLane="1" via=":C_0_1" dir="s" state="M"/>
    <connection from="main" to="accel" fromLane="0" toLane="1" via=":B_1_0" dir="s" state="M"/>
    <connection from="main" to="accel" fromLane="1" toLane="2" via=":B_1_1" dir="s" state="M"/>
    <connection from="ramp" to="accel" fromLane="0" toLane="0" via=":B_0_0" dir="s" state="M"/>

    <connection from=":B_0" to="accel" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_1" to="accel" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":B_1" to="accel" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":C_0" to="down" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_0" to="down" fromLane="1" toLane="1" dir="s" state="M"/>

</net>
