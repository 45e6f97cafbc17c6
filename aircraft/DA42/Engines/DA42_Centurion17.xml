<?xml version="1.0"?>
<!--
  DA42 engine: Thielert Centurion 1.7 (TAE 125-01) turbo-diesel, 99 kW (135 hp) take-off and maximum
  continuous power, FADEC single-lever control (see ../README.md for the sources).

  JSBSim's piston model (FGPiston) describes a carburetted/injected petrol engine with mixture,
  magnetos and manifold pressure; the Centurion's FADEC hides all of that behind one lever that sets
  the engine load in percent. This file therefore uses JSBSim's shaft-power engine (electric_engine:
  shaft power = rated power x fcs/throttle-pos-norm), and the DA42's flight_control section turns the
  pilot's power lever into that load, including the turbocharger's critical altitude (power held to
  5500 ft, falling with density above it). Fuel burn is not modelled (the mass stays constant).
-->
<electric_engine name="Centurion 1.7 (FADEC load model)">
  <power unit="WATTS"> 99000.0 </power>
</electric_engine>
