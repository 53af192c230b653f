<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="A" x="-500.0" y="0.0"/>
    <node id="R" x="-300.0" y="-45.0"/>
    <node id="B" x="0.0" y="0.0" type="priority"/>
    <node id="C" x="60.0" y="0.0" type="priority"/>
    <node id="D" x="400.0" y="0.0"/>
</nodes>
