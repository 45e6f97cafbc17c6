<?xml version="1.0"?>
<?xml-stylesheet type="text/xsl" href="http://jsbsim.sourceforge.net/JSBSim.xsl"?>
<fdm_config name="Diamond DA42 Twin Star (motionbridge)" version="2.0" release="ALPHA"
    xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> motionbridge project </author>
    <filecreationdate>2025-01-01</filecreationdate>
    <version>1.0</version>
    <description>
      Diamond DA42 Twin Star (Thielert Centurion 1.7 variant), the aircraft the ServoFlight paper's
      D-SIM-42 simulates. Geometry, mass and speeds from published figures (README.md in this folder
      lists each one with its source). The aerodynamic model is a compact stability-derivative
      model in the layout of JSBSim's c310 light twin, with every coefficient re-derived for the
      DA42's geometry (aspect ratio 11.06, wing area 16.29 m2, MAC 1.271 m) and the lift, drag and
      power tuned so that stall speeds, cruise speed and climb rate meet the published figures
      (tests/test_flightmodel_da42.py checks them).
    </description>
    <note>
      Educational model built from public data; not endorsed by Diamond Aircraft; not for training
      credit. Structural frame: x aft from the nose tip, y right, z up, inches.
    </note>
  </fileheader>

  <metrics>
    <wingarea unit="FT2"> 175.3 </wingarea>   <!-- 16.29 m2, AFM 1.4 -->
    <wingspan unit="FT"> 44.03 </wingspan>    <!-- 13.42 m, AFM 1.4 -->
    <chord unit="FT"> 4.17 </chord>           <!-- MAC 1.271 m, AFM 1.4 -->
    <htailarea unit="FT2"> 25.3 </htailarea>  <!-- 2.35 m2, AFM 1.4 -->
    <htailarm unit="FT"> 15.0 </htailarm>     <!-- estimate from the 3-view -->
    <vtailarea unit="FT2"> 26.2 </vtailarea>  <!-- 2.43 m2, AFM 1.4 -->
    <vtailarm unit="FT"> 15.5 </vtailarm>     <!-- estimate -->
    <location name="AERORP" unit="IN">
      <x> 118.0 </x> <y> 0 </y> <z> 0 </z>
    </location>
    <!-- left seat, eye about 0.85 m ahead of and 0.66 m above the nominal CG -->
    <location name="EYEPOINT" unit="IN">
      <x> 84.5 </x> <y> -12.0 </y> <z> 26.0 </z>
    </location>
    <location name="VRP" unit="IN">
      <x> 118.0 </x> <y> 0 </y> <z> 0 </z>
    </location>
  </metrics>

  <mass_balance>
    <!-- Inertia of the empty airframe from light-twin radii of gyration (Roskam, Airplane Design
         part V: Rx 0.34 b/2, Ry 0.29 L/2, Rz 0.44 (b+L)/4); JSBSim adds the point masses. -->
    <ixx unit="SLUG*FT2"> 5800 </ixx>
    <iyy unit="SLUG*FT2"> 1650 </iyy>
    <izz unit="SLUG*FT2"> 6700 </izz>
    <ixz unit="SLUG*FT2"> 0 </ixz>
    <emptywt unit="LBS"> 2758 </emptywt>   <!-- 1251 kg -->
    <location name="CG" unit="IN">
      <x> 120.0 </x> <y> 0 </y> <z> 0 </z>
    </location>
    <pointmass name="Pilot">
      <weight unit="LBS"> 176 </weight>
      <location unit="IN"> <x> 92 </x> <y> -12 </y> <z> -8 </z> </location>
    </pointmass>
    <pointmass name="Co-pilot">
      <weight unit="LBS"> 176 </weight>
      <location unit="IN"> <x> 92 </x> <y> 12 </y> <z> -8 </z> </location>
    </pointmass>
    <pointmass name="Rear left">
      <weight unit="LBS"> 0 </weight>
      <location unit="IN"> <x> 128 </x> <y> -12 </y> <z> -6 </z> </location>
    </pointmass>
    <pointmass name="Rear right">
      <weight unit="LBS"> 0 </weight>
      <location unit="IN"> <x> 128 </x> <y> 12 </y> <z> -6 </z> </location>
    </pointmass>
    <pointmass name="Nose baggage">
      <weight unit="LBS"> 0 </weight>
      <location unit="IN"> <x> 30 </x> <y> 0 </y> <z> 0 </z> </location>
    </pointmass>
    <pointmass name="Cabin baggage">
      <weight unit="LBS"> 0 </weight>
      <location unit="IN"> <x> 150 </x> <y> 0 </y> <z> -4 </z> </location>
    </pointmass>
  </mass_balance>

  <ground_reactions>
    <!-- wheelbase 1.735 m, track 2.95 m (AFM 1.4); at rest the CG is 0.89 m above the ground at the
         default loading (the published ground attitude): the locations below are the fully extended
         wheels, that much lower than at rest (the struts sink 0.255 m main, 0.154 m nose under it).

         Oleo struts (README "Landing gear", where the target figures are derived): JSBSim's
         <strut_force> function, force = - (air spring table of compression + damper table of
         compression speed x metering table of compression), in lbf, ft and ft/s; JSBSim keeps the
         result a push (FGLGear clamps a strut force above zero), so rebound damping slows the
         extension but never pulls the wheel down.
         Main gear, per leg (wheel travel of the trailing link, tyre included):
         - air spring, progressive: 300 N at 0.03 m (tyre), 1.1 kN at 0.12 m, 2.6 kN at 0.20 m,
           4 kN at 0.24 m, 7 kN (one leg's static load at 1785 kg) at 0.27 m, 14 kN at 0.31 m,
           30 kN at 0.35 m, bottoming beyond;
         - damper: an orifice, F = 1150 N/(m/s)^2 v^2 + 250 N/(m/s) v in compression, 15 kN/(m/s) in
           rebound (no bounce); the metering pin narrows the orifice with the stroke, factor
           1 / (1 - x / 0.36 m) (1.16 at 0.05 m, 2.25 at 0.20 m, 5.1 at 0.29 m and beyond), so
           that the force stays nearly level while the sink rate is absorbed (an efficiency near
           0.8); the damper works through the tyre, so it is 0 at contact and builds over the first
           5 cm (the tyre's deflection at the peak load): no force step at the instant of contact.
         Nose gear: air spring 400 N at 0.03 m, 2 kN at 0.10 m, 3.5 kN (its static load) at 0.15 m,
         7 kN at 0.19 m, bottoming beyond 0.22 m; damper 500 v^2 + 400 v in compression, 8 kN/(m/s)
         in rebound, metering 1 / (1 - x / 0.24 m) from the 5 cm tyre ramp, capped at 6 (0.20 m).
         Before: a blow-off damper (2 kN at 0.5 m/s, +0.8 kN per m/s) gave too much force at low
         sink rates and too little at high ones (1.69 g at 282 fpm, bottoming with 4.5 g at 569 fpm);
         the linear gear before it (9000 lbf/ft, 1800 lbf/(ft/s)) gave 2.5 g at 170 fpm. -->
    <contact type="BOGEY" name="NOSE">
      <location unit="IN"> <x> 63.7 </x> <y> 0 </y> <z> -41 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <strut_force>
        <function>
          <product>
            <value>-1.0</value>
            <sum>
              <table>
                <independentVar>gear/unit[0]/compression-ft</independentVar>
                <tableData>
                   0.0000         0.0
                   0.0984        89.9
                   0.3281       449.6
                   0.4921       786.8
                   0.6234      1573.7
                   0.7218      4496.2
                   0.8530     33721.3
                </tableData>
              </table>
              <product>
                <table>
                  <independentVar>gear/unit[0]/compression-velocity-fps</independentVar>
                  <tableData>
                 -13.1234     -7193.9
                  -6.5617     -3596.9
                  -3.2808     -1798.5
                  -1.6404      -899.2
                  -0.6562      -359.7
                   0.0000         0.0
                   0.3281        10.1
                   0.8202        29.5
                   1.6404        73.1
                   3.2808       202.3
                   4.9213       387.8
                   6.5617       629.5
                   8.2021       927.3
                   9.8425      1281.4
                  13.1234      2158.2
                  19.6850      4586.1
                  26.2467      7913.3
                  </tableData>
                </table>
                <table>
                  <independentVar>gear/unit[0]/compression-ft</independentVar>
                  <tableData>
                   0.0000         0.0
                   0.1640         1.3
                   0.2625         1.5
                   0.3609         1.8
                   0.4593         2.4
                   0.5577         3.4
                   0.6562         6.0
                   3.2808         6.0
                  </tableData>
                </table>
              </product>
            </sum>
          </product>
        </function>
      </strut_force>
      <max_steer unit="DEG"> 30 </max_steer>   <!-- nose wheel steering +/-30 deg -->
      <brake_group> NONE </brake_group>
      <retractable>1</retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="IN"> <x> 132.0 </x> <y> -58.1 </y> <z> -46.6 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <strut_force>
        <function>
          <product>
            <value>-1.0</value>
            <sum>
              <table>
                <independentVar>gear/unit[1]/compression-ft</independentVar>
                <tableData>
                   0.0000         0.0
                   0.0984        67.4
                   0.3937       247.3
                   0.6562       584.5
                   0.7874       899.2
                   0.8858      1573.7
                   1.0171      3147.3
                   1.1483      6744.3
                   1.3123     33721.3
                </tableData>
              </table>
              <product>
                <table>
                  <independentVar>gear/unit[1]/compression-velocity-fps</independentVar>
                  <tableData>
                 -13.1234    -13488.5
                  -6.5617     -6744.3
                  -3.2808     -3372.1
                  -1.6404     -1686.1
                  -0.6562      -674.4
                   0.0000         0.0
                   0.3281         8.2
                   0.8202        30.2
                   1.6404        92.7
                   3.2808       314.7
                   4.9213       666.0
                   6.5617      1146.5
                   8.2021      1756.3
                   9.8425      2495.4
                  13.1234      4361.3
                  19.6850      9644.3
                  26.2467     16995.6
                  </tableData>
                </table>
                <table>
                  <independentVar>gear/unit[1]/compression-ft</independentVar>
                  <tableData>
                   0.0000         0.0
                   0.1640         1.2
                   0.2625         1.3
                   0.3609         1.4
                   0.4593         1.6
                   0.5577         1.9
                   0.6562         2.2
                   0.7546         2.8
                   0.8530         3.6
                   0.9514         5.1
                   3.2808         5.1
                  </tableData>
                </table>
              </product>
            </sum>
          </product>
        </function>
      </strut_force>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> LEFT </brake_group>
      <retractable>1</retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="IN"> <x> 132.0 </x> <y> 58.1 </y> <z> -46.6 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <strut_force>
        <function>
          <product>
            <value>-1.0</value>
            <sum>
              <table>
                <independentVar>gear/unit[2]/compression-ft</independentVar>
                <tableData>
                   0.0000         0.0
                   0.0984        67.4
                   0.3937       247.3
                   0.6562       584.5
                   0.7874       899.2
                   0.8858      1573.7
                   1.0171      3147.3
                   1.1483      6744.3
                   1.3123     33721.3
                </tableData>
              </table>
              <product>
                <table>
                  <independentVar>gear/unit[2]/compression-velocity-fps</independentVar>
                  <tableData>
                 -13.1234    -13488.5
                  -6.5617     -6744.3
                  -3.2808     -3372.1
                  -1.6404     -1686.1
                  -0.6562      -674.4
                   0.0000         0.0
                   0.3281         8.2
                   0.8202        30.2
                   1.6404        92.7
                   3.2808       314.7
                   4.9213       666.0
                   6.5617      1146.5
                   8.2021      1756.3
                   9.8425      2495.4
                  13.1234      4361.3
                  19.6850      9644.3
                  26.2467     16995.6
                  </tableData>
                </table>
                <table>
                  <independentVar>gear/unit[2]/compression-ft</independentVar>
                  <tableData>
                   0.0000         0.0
                   0.1640         1.2
                   0.2625         1.3
                   0.3609         1.4
                   0.4593         1.6
                   0.5577         1.9
                   0.6562         2.2
                   0.7546         2.8
                   0.8530         3.6
                   0.9514         5.1
                   3.2808         5.1
                  </tableData>
                </table>
              </product>
            </sum>
          </product>
        </function>
      </strut_force>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> RIGHT </brake_group>
      <retractable>1</retractable>
    </contact>
    <contact type="STRUCTURE" name="TAIL">
      <location unit="IN"> <x> 330 </x> <y> 0 </y> <z> -10 </z> </location>
      <static_friction> 0.2 </static_friction>
      <dynamic_friction> 0.2 </dynamic_friction>
      <spring_coeff unit="LBS/FT"> 20000 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 1000 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="NOSE_TIP">
      <location unit="IN"> <x> 2 </x> <y> 0 </y> <z> -5 </z> </location>
      <static_friction> 0.2 </static_friction>
      <dynamic_friction> 0.2 </dynamic_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="BELLY">
      <location unit="IN"> <x> 120 </x> <y> 0 </y> <z> -22 </z> </location>
      <static_friction> 0.2 </static_friction>
      <dynamic_friction> 0.2 </dynamic_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_TIP">
      <location unit="IN"> <x> 128 </x> <y> -264 </y> <z> 8 </z> </location>
      <static_friction> 0.2 </static_friction>
      <dynamic_friction> 0.2 </dynamic_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_TIP">
      <location unit="IN"> <x> 128 </x> <y> 264 </y> <z> 8 </z> </location>
      <static_friction> 0.2 </static_friction>
      <dynamic_friction> 0.2 </dynamic_friction>
      <spring_coeff unit="LBS/FT"> 10000 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 2000 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="DA42_Centurion17">
      <feed>0</feed>
      <thruster file="DA42_MTV6_prop">
        <location unit="IN"> <x> 68 </x> <y> -62 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0.0 </p_factor>
      </thruster>
    </engine>
    <engine file="DA42_Centurion17">
      <feed>1</feed>
      <thruster file="DA42_MTV6_prop">
        <location unit="IN"> <x> 68 </x> <y> 62 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0.0 </p_factor>
      </thruster>
    </engine>
    <!-- 2 x 25 US gal usable Jet-A1 (AFM 1.8, standard tanks), 6.7 lb/US gal -->
    <tank type="FUEL">
      <location unit="IN"> <x> 120 </x> <y> -80 </y> <z> -4 </z> </location>
      <capacity unit="LBS"> 174 </capacity>
      <contents unit="LBS"> 120 </contents>
    </tank>
    <tank type="FUEL">
      <location unit="IN"> <x> 120 </x> <y> 80 </y> <z> -4 </z> </location>
      <capacity unit="LBS"> 174 </capacity>
      <contents unit="LBS"> 120 </contents>
    </tank>
  </propulsion>

  <flight_control name="DA42">

    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input>fcs/elevator-cmd-norm</input>
        <input>fcs/pitch-trim-cmd-norm</input>
        <clipto> <min>-1</min> <max>1</max> </clipto>
      </summer>
      <!-- elevator travel: 15 deg trailing edge up (-), 13 deg down (+) -->
      <aerosurface_scale name="fcs/elevator-control">
        <input>fcs/pitch-trim-sum</input>
        <range> <min>-15.0</min> <max>13.0</max> </range>
        <gain>0.0174533</gain>
        <output>fcs/elevator-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/elevator-pos-normalizer">
        <input>fcs/elevator-pos-rad</input>
        <domain> <min>-0.261799</min> <max>0.226893</max> </domain>
        <range> <min>-1</min> <max>1</max> </range>
        <output>fcs/elevator-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input>fcs/aileron-cmd-norm</input>
        <input>fcs/roll-trim-cmd-norm</input>
        <clipto> <min>-1</min> <max>1</max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/left-aileron-control">
        <input>fcs/roll-trim-sum</input>
        <range> <min>-18.0</min> <max>18.0</max> </range>
        <gain>0.0174533</gain>
        <output>fcs/left-aileron-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/right-aileron-control">
        <input>-fcs/roll-trim-sum</input>
        <range> <min>-18.0</min> <max>18.0</max> </range>
        <gain>0.0174533</gain>
        <output>fcs/right-aileron-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/aileron-pos-normalizer">
        <input>fcs/left-aileron-pos-rad</input>
        <domain> <min>-0.314159</min> <max>0.314159</max> </domain>
        <range> <min>-1</min> <max>1</max> </range>
        <output>fcs/left-aileron-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/yaw-trim-sum">
        <input>fcs/rudder-cmd-norm</input>
        <input>fcs/yaw-trim-cmd-norm</input>
        <clipto> <min>-1</min> <max>1</max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/rudder-control">
        <input>fcs/yaw-trim-sum</input>
        <range> <min>-27</min> <max>27</max> </range>
        <gain>0.0174533</gain>
        <output>fcs/rudder-pos-rad</output>
      </aerosurface_scale>
      <aerosurface_scale name="fcs/rudder-pos-normalizer">
        <input>fcs/rudder-pos-rad</input>
        <domain> <min>-0.471239</min> <max>0.471239</max> </domain>
        <range> <min>-1</min> <max>1</max> </range>
        <output>fcs/rudder-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Flaps">
      <!-- UP 0, APP 20, LDG 42 deg; fcs/flap-cmd-norm 0, 20/42, 1 -->
      <kinematic name="fcs/flaps-control">
        <input>fcs/flap-cmd-norm</input>
        <traverse>
          <setting> <position> 0 </position> <time> 0 </time> </setting>
          <setting> <position> 20 </position> <time> 4 </time> </setting>
          <setting> <position> 42 </position> <time> 4 </time> </setting>
        </traverse>
        <output>fcs/flap-pos-deg</output>
      </kinematic>
      <aerosurface_scale name="fcs/flap-pos-normalizer">
        <input>fcs/flap-pos-deg</input>
        <domain> <min>0</min> <max>42</max> </domain>
        <range> <min>0</min> <max>1</max> </range>
        <output>fcs/flap-pos-norm</output>
      </aerosurface_scale>
    </channel>

    <channel name="Landing Gear">
      <kinematic name="gear/gear-control">
        <input>gear/gear-cmd-norm</input>
        <traverse>
          <setting> <position> 0 </position> <time> 0 </time> </setting>
          <setting> <position> 1 </position> <time> 6 </time> </setting>
        </traverse>
        <output>gear/gear-pos-norm</output>
      </kinematic>
    </channel>

    <channel name="Power (FADEC)">
      <!-- Single power lever per engine = engine load. The turbocharger holds rated power to the
           critical altitude of 5500 ft (Plane & Pilot, Aug 2005); above it the available load
           falls with air density: load = lever * min(1, rho / rho(5500 ft ISA)). -->
      <fcs_function name="systems/fadec/altitude-factor">
        <function>
          <min>
            <value>1.0</value>
            <quotient>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>0.0020173</value>
            </quotient>
          </min>
        </function>
      </fcs_function>
      <!-- engine 0: a diesel delivers about constant torque below its rated 2300 rpm, so the load is
           also capped at rpm / 2300 (at least 0.4 %, which still spins a stopped propeller up);
           idle is 3 % load (the FADEC idles the engine). The load is multiplied by the engine's
           running flag (propulsion/engine[0]/set-running: JSBSim's shaft-power engine itself ignores
           it), so set-running = 0 stops the engine. A stopped engine turned by its windmilling
           propeller absorbs its friction and pumping power instead: a diesel's motoring friction
           mean effective pressure is about 10 % of the Centurion's brake mean effective pressure at
           rated speed (Heywood, Internal Combustion Engine Fundamentals, ch. 13: fmep of 1.5-2 bar
           at these speeds against a bmep near 17 bar), and it grows about linearly with speed, so
           the friction power is -0.10 (rpm / 2300)^2 of the rated power. -->
      <fcs_function name="systems/fadec/load-0">
        <function>
          <sum>
            <product>
              <property>propulsion/engine[0]/set-running</property>
              <min>
                <max>
                  <value>0.004</value>
                  <quotient>
                    <property>propulsion/engine[0]/propeller-rpm</property>
                    <value>2300.0</value>
                  </quotient>
                </max>
                <product>
                  <max>
                    <value>0.03</value>
                    <property>fcs/throttle-cmd-norm[0]</property>
                  </max>
                  <property>systems/fadec/altitude-factor</property>
                </product>
              </min>
            </product>
            <product>
              <value>-0.10</value>
              <difference>
                <value>1.0</value>
                <property>propulsion/engine[0]/set-running</property>
              </difference>
              <quotient>
                <property>propulsion/engine[0]/propeller-rpm</property>
                <value>2300.0</value>
              </quotient>
              <quotient>
                <property>propulsion/engine[0]/propeller-rpm</property>
                <value>2300.0</value>
              </quotient>
            </product>
          </sum>
        </function>
        <output>fcs/throttle-pos-norm[0]</output>
      </fcs_function>
      <!-- engine 1: a diesel delivers about constant torque below its rated 2300 rpm, so the load is
           also capped at rpm / 2300 (at least 0.4 %, which still spins a stopped propeller up);
           idle is 3 % load (the FADEC idles the engine). The load is multiplied by the engine's
           running flag (propulsion/engine[1]/set-running: JSBSim's shaft-power engine itself ignores
           it), so set-running = 0 stops the engine. A stopped engine turned by its windmilling
           propeller absorbs its friction and pumping power instead: a diesel's motoring friction
           mean effective pressure is about 10 % of the Centurion's brake mean effective pressure at
           rated speed (Heywood, Internal Combustion Engine Fundamentals, ch. 13: fmep of 1.5-2 bar
           at these speeds against a bmep near 17 bar), and it grows about linearly with speed, so
           the friction power is -0.10 (rpm / 2300)^2 of the rated power. -->
      <fcs_function name="systems/fadec/load-1">
        <function>
          <sum>
            <product>
              <property>propulsion/engine[1]/set-running</property>
              <min>
                <max>
                  <value>0.004</value>
                  <quotient>
                    <property>propulsion/engine[1]/propeller-rpm</property>
                    <value>2300.0</value>
                  </quotient>
                </max>
                <product>
                  <max>
                    <value>0.03</value>
                    <property>fcs/throttle-cmd-norm[1]</property>
                  </max>
                  <property>systems/fadec/altitude-factor</property>
                </product>
              </min>
            </product>
            <product>
              <value>-0.10</value>
              <difference>
                <value>1.0</value>
                <property>propulsion/engine[1]/set-running</property>
              </difference>
              <quotient>
                <property>propulsion/engine[1]/propeller-rpm</property>
                <value>2300.0</value>
              </quotient>
              <quotient>
                <property>propulsion/engine[1]/propeller-rpm</property>
                <value>2300.0</value>
              </quotient>
            </product>
          </sum>
        </function>
        <output>fcs/throttle-pos-norm[1]</output>
      </fcs_function>
      <!-- propeller governor: 2300 rpm at full load down to 1300 rpm at idle (FADEC schedule).
           The FADEC drives the governor itself, so its output is the governor's input,
           fcs/advance-pos-norm[i]: JSBSim's FGFCS::Run copies fcs/advance-cmd-norm[i] into
           advance-pos-norm[i] before it runs the channels, so a channel that wrote the command
           would be overridden every frame by whatever a host writes to the command (a generic
           host sets the propeller lever to 1, which would make the governor ask for 2300 rpm). -->
      <pure_gain name="systems/fadec/advance-0">
        <input>fcs/throttle-cmd-norm[0]</input>
        <gain>1.0</gain>
        <output>fcs/advance-pos-norm[0]</output>
      </pure_gain>
      <pure_gain name="systems/fadec/advance-1">
        <input>fcs/throttle-cmd-norm[1]</input>
        <gain>1.0</gain>
        <output>fcs/advance-pos-norm[1]</output>
      </pure_gain>
    </channel>
  </flight_control>

  <aerodynamics>

    <function name="aero/function/kCLge">
      <description>Lift gain in ground effect (c310 table)</description>
      <table>
        <independentVar>aero/h_b-mac-ft</independentVar>
        <tableData>
          0.0  1.203
          0.1  1.127
          0.15 1.090
          0.2  1.073
          0.3  1.046
          0.4  1.055
          0.5  1.019
          0.6  1.013
          0.7  1.008
          0.8  1.006
          0.9  1.003
          1.0  1.002
          1.1  1.000
        </tableData>
      </table>
    </function>

    <function name="aero/function/rudder-effective-rad">
      <description>Effective rudder angle: a plain control surface loses effectiveness at large
        deflections (the flow separates from its hinge line). The factor K' is USAF DATCOM's
        empirical correction for plain flaps of about 30 % chord (section 6.1.1.1): 1 up to 12 deg,
        0.92 at 15, 0.78 at 20, 0.66 at 24, 0.59 at the 27 deg stop; effective angle = K' x angle.
        Side force, roll and yaw moment due to rudder use it.</description>
      <table>
        <independentVar>fcs/rudder-pos-rad</independentVar>
        <tableData>
           -0.4712   -0.2780
           -0.4189   -0.2765
           -0.3491   -0.2723
           -0.2618   -0.2409
           -0.2094   -0.2094
            0.0000    0.0000
            0.2094    0.2094
            0.2618    0.2409
            0.3491    0.2723
            0.4189    0.2765
            0.4712    0.2780
        </tableData>
      </table>
    </function>

    <axis name="LIFT">
      <function name="aero/coefficient/CLwbt">
        <description>Lift of wing, body and tail versus alpha and flap setting. Linear part:
          CL = CL0 + 5.0 alpha (per rad; lifting-line slope of an aspect-ratio-11 wing with
          downwash-reduced tail contribution); stall at 16 deg clean, 15 deg APP, 14 deg LDG;
          flap increments 0.30 (APP) and 0.58 (LDG); values tuned to the published stall speeds.</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/function/kCLge</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <independentVar lookup="column">fcs/flap-pos-deg</independentVar>
            <tableData>
                          0.0     20.0    42.0
              -3.1416     0.00    0.00    0.00
              -1.5708     0.00    0.00    0.00
              -0.5236    -0.60   -0.45   -0.30
              -0.2618    -0.92   -0.70   -0.45
              -0.1745    -0.573  -0.273   0.007
               0.0000     0.300   0.600   0.880
               0.1745     1.173   1.473   1.753
               0.2094     1.347   1.647   1.927
               0.2443     1.500   1.810   2.050
               0.2618     1.565   1.860   2.000
               0.2793     1.620   1.820   1.900
               0.3142     1.450   1.600   1.700
               0.3491     1.200   1.350   1.450
               0.4363     1.000   1.100   1.150
               0.7854     1.000   1.050   1.100
               1.5708     0.00    0.00    0.00
               3.1416     0.00    0.00    0.00
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/coefficient/CLde">
        <description>Lift due to elevator: tail-area ratio 0.144 x tail slope 3.5 x flap effectiveness 0.6</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-pos-rad</property>
          <value>0.30</value>
        </product>
      </function>
      <function name="aero/coefficient/CLadot">
        <description>Lift due to alpha rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/alphadot-rad_sec</property>
          <property>aero/ci2vel</property>
          <value>1.7</value>
        </product>
      </function>
      <function name="aero/coefficient/CLq">
        <description>Lift due to pitch rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>velocities/q-aero-rad_sec</property>
          <property>aero/ci2vel</property>
          <value>4.5</value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/coefficient/CD0">
        <description>Zero-lift drag, clean (composite airframe, laminar wing): tuned to cruise speed</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value>0.0225</value>
        </product>
      </function>
      <function name="aero/coefficient/CDi">
        <description>Induced drag CL^2 / (pi e A), A = 11.06, e = 0.85 (winglets)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/cl-squared</property>
          <value>0.03386</value>
        </product>
      </function>
      <function name="aero/coefficient/CDsep">
        <description>Separation drag past the stall</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>aero/alpha-rad</independentVar>
            <tableData>
              -1.5708  1.20
              -0.3491  0.10
              -0.2618  0.00
               0.2443  0.00
               0.3142  0.06
               0.4363  0.25
               0.7854  0.80
               1.5708  1.20
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/coefficient/CDflap">
        <description>Flap drag: APP 0.012, LDG 0.045</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>fcs/flap-pos-deg</independentVar>
            <tableData>
               0.0  0.000
              20.0  0.012
              42.0  0.045
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/coefficient/CDgear">
        <description>Landing gear drag</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>gear/gear-pos-norm</property>
          <value>0.018</value>
        </product>
      </function>
      <function name="aero/coefficient/CDde">
        <description>Drag due to elevator deflection</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/mag-elevator-pos-rad</property>
          <value>0.04</value>
        </product>
      </function>
      <function name="aero/coefficient/CDbeta">
        <description>Drag due to sideslip</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/mag-beta-rad</property>
          <value>0.15</value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/coefficient/CYb">
        <description>Side force due to sideslip</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <value>-0.60</value>
        </product>
      </function>
      <function name="aero/coefficient/CYp">
        <description>Side force due to roll rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value>-0.10</value>
        </product>
      </function>
      <function name="aero/coefficient/CYr">
        <description>Side force due to yaw rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value>0.30</value>
        </product>
      </function>
      <function name="aero/coefficient/CYdr">
        <description>Side force due to rudder (positive rudder = trailing edge left): a_v (S_v / S) tau eta_v = 2.78 x 0.1495 x 0.52 x 0.9, with a_v the fin's lift slope (effective aspect ratio 2.2, the T-tail's end-plate effect included, 2 pi A / (2 + sqrt(A^2 + 4))), tau the rudder's effectiveness for about 30 % chord (DATCOM 6.1.1.1), eta_v 0.9; times the effective rudder angle</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/function/rudder-effective-rad</property>
          <value>0.19</value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/coefficient/Clb">
        <description>Roll moment due to sideslip (5 deg dihedral)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value>-0.10</value>
        </product>
      </function>
      <function name="aero/coefficient/Clp">
        <description>Roll damping (high aspect ratio)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value>-0.55</value>
        </product>
      </function>
      <function name="aero/coefficient/Clr">
        <description>Roll moment due to yaw rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value>0.10</value>
        </product>
      </function>
      <function name="aero/coefficient/Clda">
        <description>Roll moment due to aileron</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>fcs/left-aileron-pos-rad</property>
          <value>0.15</value>
        </product>
      </function>
      <function name="aero/coefficient/Cldr">
        <description>Roll moment due to rudder: CYdr x z_v / b, fin centre of pressure about 1.0 m above the CG</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/function/rudder-effective-rad</property>
          <value>0.014</value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/coefficient/Cm0">
        <description>Pitch moment at zero alpha (trims cruise near zero elevator)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <value>-0.025</value>
        </product>
      </function>
      <function name="aero/coefficient/Cmalpha">
        <description>Static stability about the nominal CG: static margin about 16 % MAC</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/alpha-rad</property>
          <value>-0.80</value>
        </product>
      </function>
      <function name="aero/coefficient/Cmadot">
        <description>Pitch moment due to alpha rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property>
          <property>aero/alphadot-rad_sec</property>
          <value>-6.0</value>
        </product>
      </function>
      <function name="aero/coefficient/Cmq">
        <description>Pitch damping: -2 a_t V_h l_t/c with tail volume 0.52</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value>-15.0</value>
        </product>
      </function>
      <function name="aero/coefficient/Cmde">
        <description>Elevator power: -a_t V_h tau = -3.5 x 0.52 x 0.66</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>fcs/elevator-pos-rad</property>
          <value>-1.20</value>
        </product>
      </function>
      <function name="aero/coefficient/Cmflap">
        <description>Pitch moment due to flaps</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <table>
            <independentVar>fcs/flap-pos-deg</independentVar>
            <tableData>
               0.0   0.000
              20.0  -0.030
              42.0  -0.060
            </tableData>
          </table>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/coefficient/Cnb">
        <description>Weathercock stability</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value>0.08</value>
        </product>
      </function>
      <function name="aero/coefficient/Cnp">
        <description>Yaw moment due to roll rate</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value>-0.04</value>
        </product>
      </function>
      <function name="aero/coefficient/Cnr">
        <description>Yaw damping</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value>-0.15</value>
        </product>
      </function>
      <function name="aero/coefficient/Cnda">
        <description>Adverse yaw due to aileron</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>fcs/left-aileron-pos-rad</property>
          <value>-0.012</value>
        </product>
      </function>
      <function name="aero/coefficient/Cndr">
        <description>Yaw moment due to rudder (positive rudder = trailing edge left = nose left): -a_v V_v tau eta_v = -2.78 x 0.0526 x 0.52 x 0.9 (V_v = S_v l_v / (S b)); times the effective rudder angle (large deflections lose effectiveness: aero/function/rudder-effective-rad). The earlier -0.075 per rad of geometric angle (tau 0.66, no loss at large deflection) gave an extrapolated V_MC of about 47 KIAS against the DA42's 68</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/function/rudder-effective-rad</property>
          <value>-0.068</value>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
