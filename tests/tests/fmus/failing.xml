<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Failing" instantiationToken="{emslev-failing-test-fmu}">
  <CoSimulation modelIdentifier="failing"/>
  <ModelVariables>
    <Float64 name="u" valueReference="1" causality="input" start="0"/>
    <Float64 name="y" valueReference="2" causality="output"/>
    <Float64 name="fail_at" valueReference="3" causality="parameter" variability="fixed" start="-1"/>
    <Float64 name="crash" valueReference="4" causality="parameter" variability="fixed" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies="1"/>
  </ModelStructure>
</fmiModelDescription>
