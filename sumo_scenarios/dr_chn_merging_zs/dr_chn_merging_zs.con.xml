<?xml version="1.0" encoding="UTF-8"?>
<!--
  generator: qlk-sumo sumo_scenarios.lanelet2sumo
  map: DR_CHN_Merging_ZS2.osm
  sumo: Eclipse SUMO netconvert 1.28.0
-->
<connections version="1.20">
    <connection from="e30017_30016_30000" to="e30021_30022_30039" fromLane="2" toLane="2"/>
    <connection from="e30001_30040_30002" to="e30017_30016_30000" fromLane="0" toLane="0"/>
    <connection from="e30001_30040_30002" to="e30017_30016_30000" fromLane="2" toLane="2"/>
    <connection from="e30003_30004_30005" to="e30001_30040_30002" fromLane="0" toLane="0"/>
    <connection from="e30003_30004_30005" to="e30001_30040_30002" fromLane="1" toLane="1"/>
    <connection from="e30003_30004_30005" to="e30001_30040_30002" fromLane="2" toLane="2"/>
    <connection from="e30006_30007_30008" to="e30003_30004_30005" fromLane="0" toLane="0"/>
    <connection from="e30006_30007_30008" to="e30003_30004_30005" fromLane="1" toLane="1"/>
    <connection from="e30006_30007_30008" to="e30003_30004_30005" fromLane="2" toLane="2"/>
    <connection from="e30034_30046_30010" to="e30033_30047_30009" fromLane="2" toLane="2"/>
    <connection from="e30035_30045_30011" to="e30034_30046_30010" fromLane="2" toLane="2"/>
    <connection from="e30036_30031_30015_30012" to="e30035_30045_30011" fromLane="3" toLane="2"/>
    <connection from="e30026_30013" to="e30036_30031_30015_30012" fromLane="1" toLane="3"/>
    <connection from="e30014_30020" to="e30026_30013" fromLane="0" toLane="0"/>
    <connection from="e30036_30031_30015_30012" to="e30035_30045_30011" fromLane="2" toLane="1"/>
    <connection from="e30017_30016_30000" to="e30021_30022_30039" fromLane="1" toLane="1"/>
    <connection from="e30017_30016_30000" to="e30021_30022_30039" fromLane="0" toLane="0"/>
    <connection from="e30014_30020" to="e30026_30013" fromLane="1" toLane="1"/>
    <connection from="e30021_30022_30039" to="e30028_30023_30029" fromLane="0" toLane="0"/>
    <connection from="e30021_30022_30039" to="e30028_30023_30029" fromLane="1" toLane="1"/>
    <connection from="e30028_30023_30029" to="e30037_30042" fromLane="1" toLane="0"/>
    <connection from="e30025_30024" to="e30036_30031_30015_30012" fromLane="1" toLane="1"/>
    <connection from="e30025_30024" to="e30036_30031_30015_30012" fromLane="0" toLane="0"/>
    <connection from="e30026_30013" to="e30036_30031_30015_30012" fromLane="0" toLane="2"/>
    <connection from="e30038_30027" to="e30014_30020" fromLane="1" toLane="1"/>
    <connection from="e30028_30023_30029" to="e30037_30042" fromLane="2" toLane="1"/>
    <connection from="e30030_30048" to="e30038_30027" fromLane="0" toLane="0"/>
    <connection from="e30036_30031_30015_30012" to="e30035_30045_30011" fromLane="1" toLane="0"/>
    <connection from="e30044_30032" to="e30025_30024" fromLane="1" toLane="1"/>
    <connection from="e30034_30046_30010" to="e30033_30047_30009" fromLane="0" toLane="0"/>
    <connection from="e30035_30045_30011" to="e30034_30046_30010" fromLane="0" toLane="0"/>
    <connection from="e30037_30042" to="e30018_30019" fromLane="0" toLane="0"/>
    <connection from="e30038_30027" to="e30014_30020" fromLane="0" toLane="0"/>
    <connection from="e30021_30022_30039" to="e30028_30023_30029" fromLane="2" toLane="2"/>
    <connection from="e30001_30040_30002" to="e30017_30016_30000" fromLane="1" toLane="1"/>
    <connection from="e30041_30043" to="e30044_30032" fromLane="0" toLane="0"/>
    <connection from="e30037_30042" to="e30018_30019" fromLane="1" toLane="1"/>
    <connection from="e30041_30043" to="e30044_30032" fromLane="1" toLane="1"/>
    <connection from="e30044_30032" to="e30025_30024" fromLane="0" toLane="0"/>
    <connection from="e30035_30045_30011" to="e30034_30046_30010" fromLane="1" toLane="1"/>
    <connection from="e30034_30046_30010" to="e30033_30047_30009" fromLane="1" toLane="1"/>
    <connection from="e30030_30048" to="e30038_30027" fromLane="1" toLane="1"/>
</connections>
