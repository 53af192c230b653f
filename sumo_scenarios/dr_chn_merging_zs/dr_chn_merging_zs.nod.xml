<?xml version="1.0" encoding="UTF-8"?>
<!--
  generator: qlk-sumo sumo_scenarios.lanelet2sumo
  map: DR_CHN_Merging_ZS2.osm
  sumo: Eclipse SUMO netconvert 1.28.0
-->
<nodes version="1.20">
    <node id="n0" x="1063.21" y="942.32" type="priority"/>
    <node id="n1" x="1028.71" y="945.93" type="priority"/>
    <node id="n2" x="1021.12" y="947.41" type="priority"/>
    <node id="n3" x="995.33" y="954.13" type="priority"/>
    <node id="n4" x="1089.18" y="953.10" type="priority"/>
    <node id="n5" x="1080.61" y="942.13" type="priority"/>
    <node id="n6" x="1147.43" y="952.48" type="priority"/>
    <node id="n7" x="1089.26" y="942.48" type="priority"/>
    <node id="n8" x="1080.26" y="956.85" type="priority"/>
    <node id="n9" x="1109.97" y="945.50" type="priority"/>
    <node id="n10" x="1118.57" y="956.05" type="priority"/>
    <node id="n11" x="1146.38" y="961.31" type="priority"/>
    <node id="n12" x="998.45" y="965.96" type="priority"/>
    <node id="n13" x="1023.83" y="959.88" type="priority"/>
    <node id="n14" x="1031.39" y="958.60" type="priority"/>
    <node id="n15" x="1063.78" y="955.87" type="priority"/>
    <node id="n16" x="1119.84" y="947.68" type="priority"/>
    <node id="n17" x="1108.15" y="954.66" type="priority"/>
    <node id="n18" x="1107.47" y="964.05" type="priority"/>
    <node id="n19" x="1146.34" y="971.76" type="priority"/>
    <node id="n20" x="1089.07" y="961.67" type="priority"/>
</nodes>
