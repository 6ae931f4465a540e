<?xml version="1.0"?>
<!--
  The paper's quadrotor: rotors_simulator's "ardrone" as the paper flew it in Gazebo, as a JSBSim model.

  Sources. The paper (Vestnik NSU, Inf. Tech., 2020, 18(3)) gives mass 1.5 kg and
  Ixx = Iyy = 0.0458929, Izz = 0.0977 kg m^2. Everything else is rotors_simulator's ardrone
  (ethz-asl/rotors_simulator, rotors_description/urdf/ardrone.xacro, the rotor macro in
  multirotor_base.xacro, the motor plugin rotors_gazebo_plugins/src/gazebo_motor_model.cpp):
    arm_length 0.09 m, rotors at (+-sqrt2*arm, +-sqrt2*arm) = (+-0.127279, +-0.127279) m,
    rotor_offset_top 0.023 m
    motor_constant 8.54858e-06 N/(rad/s)^2    thrust = k w^2, along the rotor axis (body -Z)
    moment_constant 0.016 m                   reaction torque = c * thrust, opposite the spin
    time_constant_up 0.0125 s, time_constant_down 0.025 s   first-order lag of the rotor speed
    max_rot_velocity 838 rad/s                the reference speed is clipped to it
    rotor_drag_coefficient 8.06428e-05 N s/m per rad/s    F = -|w| c v_perp (Martin and Salaun 2010);
                                              rotors_simulator takes v from the ground, we from the air
    body box 0.3 x 0.3 x 0.16 m (the collision box): the basis of the body drag and the legs.
  rotors_simulator's rolling_moment_coefficient (1e-06) is left out: it acts along the airspeed with
  the same sign for every rotor there, but a real rotor's rolling moment follows its spin, so on a
  quad the counter-rotating pairs cancel it.
  The ardrone.xacro Ixx is 0.0347563; the paper's 0.0458929 (= Iyy) is used, as the paper says.

  Frames. Locations are JSBSim structural (x aft, y right, z up, metres from the CG); forces and
  moments are body FRD. Motor order and spin are the project's: front-left CW, front-right CCW,
  rear-right CW, rear-left CCW seen from above (the same as the ardrone's). A CW rotor's reaction
  torque yaws the body CCW, i.e. negative N in FRD.

  Inputs:  rotors/{fl,fr,rr,rl}/cmd-norm        0..1, fraction of the maximum rotor speed
           rotors/{fl,fr,rr,rl}/lag-factor-{up,down}  1 - exp(-dt/tau) of the motor lag; the values here are for
                                                dt = 1 ms, and the wrapper recomputes them for its dt
  Outputs: rotors/{fl,fr,rr,rl}/speed-rad_sec   rotor speed after the motor lag
           forces/fbz-external-lbs              minus the four rotors' thrust, k w^2 each (JSBSim's sum of
                                                the external forces, all along body -Z)
  Wind comes from JSBSim's atmosphere (atmosphere/wind-north-fps, -east-fps, -down-fps) and acts
  through the drag terms, which use the air-relative body velocity (velocities/u-aero-fps etc.).
-->

<!-- Cost. JSBSim evaluates everything below at every physics step (1 kHz), and what that costs is the
     number of system components, function nodes and property reads. So the figures are XML entities,
     named once here and used as literal values (a literal costs JSBSim nothing, a property read does);
     the lag factor is a constant rather than an exp() per step; and each rotor's thrust is computed where
     it is used, in the external reactions, rather than by one more system component. -->
<!DOCTYPE fdm_config [
  <!ENTITY MAX_SPEED "838">              <!-- rad/s -->
  <!ENTITY MOTOR_CONSTANT "8.54858e-06"> <!-- N per (rad/s)^2 -->
  <!ENTITY MOMENT_CONSTANT "0.016">      <!-- N m of reaction torque per N of thrust -->
  <!ENTITY ROTOR_DRAG "8.06428e-05">     <!-- N per (m/s) per (rad/s) -->
  <!ENTITY CDA_SIDE "0.05">              <!-- m^2 -->
  <!ENTITY CDA_TOP "0.095">              <!-- m^2 -->
  <!-- The airframe (autopilot/sim/airframe.py): the nominal figures here; JSBSimQuad writes a copy with these
       entities replaced to fly a heavier, unbalanced or unevenly motored vehicle. Per rotor, the paper's order:
       its motor constant (thrust per (rad/s)^2, its reaction torque scales with it). -->
  <!ENTITY MASS_KG "1.5">
  <!ENTITY IXX_SLUG_FT2 "0.03384887">
  <!ENTITY IYY_SLUG_FT2 "0.03384887">
  <!ENTITY IZZ_SLUG_FT2 "0.07205982">
  <!ENTITY CG_X_M "0">                   <!-- structural: x aft, y right, z up, from the rotors' centre -->
  <!ENTITY CG_Y_M "0">
  <!ENTITY CG_Z_M "0">
  <!ENTITY K_FL "8.54858e-06">
  <!ENTITY K_FR "8.54858e-06">
  <!ENTITY K_RR "8.54858e-06">
  <!ENTITY K_RL "8.54858e-06">
]>
<fdm_config name="quadrotor" version="2.0" release="BETA">

  <fileheader>
    <author>pyquad-autopilot</author>
    <description>1.5 kg X-frame quadrotor (rotors_simulator ardrone figures) for lockstep SIL</description>
    <reference refID="rotors" author="F. Furrer et al." title="RotorS - A Modular Gazebo MAV Simulator Framework" date="2016"/>
  </fileheader>

  <metrics>
    <!-- Reference figures JSBSim requires; no coefficient below is scaled by them. -->
    <wingarea unit="M2">0.09</wingarea>
    <wingspan unit="M">0.3</wingspan>
    <chord unit="M">0.3</chord>
    <!-- Aerodynamic forces act at the CG: drag makes no moment. The eyepoint is the CG too. -->
    <location name="AERORP" unit="M">
      <x>0</x>
      <y>0</y>
      <z>0</z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x>0</x>
      <y>0</y>
      <z>0</z>
    </location>
    <location name="VRP" unit="M">
      <x>0</x>
      <y>0</y>
      <z>0</z>
    </location>
  </metrics>

  <mass_balance>
    <!-- The paper's Ixx = Iyy = 0.0458929 and Izz = 0.0977 kg m^2, given in slug ft^2 (1 slug ft^2 =
         1.3558179 kg m^2) because JSBSim's own KG*M2 factor is 1e-4 off. -->
    <ixx unit="SLUG*FT2">&IXX_SLUG_FT2;</ixx>
    <iyy unit="SLUG*FT2">&IYY_SLUG_FT2;</iyy>
    <izz unit="SLUG*FT2">&IZZ_SLUG_FT2;</izz>
    <ixy unit="SLUG*FT2">0</ixy>
    <ixz unit="SLUG*FT2">0</ixz>
    <iyz unit="SLUG*FT2">0</iyz>
    <emptywt unit="KG">&MASS_KG;</emptywt>
    <location name="CG" unit="M">
      <x>&CG_X_M;</x>
      <y>&CG_Y_M;</y>
      <z>&CG_Z_M;</z>
    </location>
  </mass_balance>

  <ground_reactions>
    <!-- Four legs under the rotors, at the bottom of the 0.16 m body box. Per leg: 4 x 3700 N/m holds
         1.5 kg at 1.0 mm deflection (a 16 Hz bounce mode, well inside the 1 kHz physics); 4 x 60 N s/m
         in compression is 0.8 of critical damping; 400 N s/m on the rebound lets the legs push back
         only slower than about 1 cm/s, so a 2 m/s touchdown does not throw the vehicle back up and it
         settles in about 0.2 s. STRUCTURE contacts have Coulomb friction in every direction (no rolling
         wheel), and JSBSim's static-friction solver holds the vehicle still on the ground. -->
    <contact type="STRUCTURE" name="leg-fl">
      <location unit="M">
        <x>-0.127279</x>
        <y>-0.127279</y>
        <z>-0.08</z>
      </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">3700</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
      <damping_coeff_rebound unit="N/M/SEC">400</damping_coeff_rebound>
    </contact>
    <contact type="STRUCTURE" name="leg-fr">
      <location unit="M">
        <x>-0.127279</x>
        <y>0.127279</y>
        <z>-0.08</z>
      </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">3700</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
      <damping_coeff_rebound unit="N/M/SEC">400</damping_coeff_rebound>
    </contact>
    <contact type="STRUCTURE" name="leg-rr">
      <location unit="M">
        <x>0.127279</x>
        <y>0.127279</y>
        <z>-0.08</z>
      </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">3700</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
      <damping_coeff_rebound unit="N/M/SEC">400</damping_coeff_rebound>
    </contact>
    <contact type="STRUCTURE" name="leg-rl">
      <location unit="M">
        <x>0.127279</x>
        <y>-0.127279</y>
        <z>-0.08</z>
      </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">3700</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
      <damping_coeff_rebound unit="N/M/SEC">400</damping_coeff_rebound>
    </contact>
  </ground_reactions>

  <system name="rotors">
    <!-- rotors_simulator ardrone figures (see the header), as read-only readouts: the functions below use
         the entities. -->
    <property value="&MAX_SPEED;">rotors/max-speed-rad_sec</property>
    <property value="&MOTOR_CONSTANT;">rotors/motor-constant</property> <!-- N per (rad/s)^2 -->
    <property value="&MOMENT_CONSTANT;">rotors/moment-constant-m</property> <!-- N m of reaction torque per N -->
    <property value="0.0125">rotors/time-constant-up-sec</property>
    <property value="0.025">rotors/time-constant-down-sec</property>
    <property value="&ROTOR_DRAG;">rotors/drag-coefficient</property> <!-- N per (m/s) per (rad/s) -->
    <!-- Body drag, quadratic: in the rotor plane 0.5 rho |v_xy| v_xy CdA_side, whatever the heading (the
         box's 0.3 x 0.16 m side), and along body z 0.5 rho |w| w CdA_top (its 0.3 x 0.3 m top); Cd 1.05,
         a bluff box's. -->
    <property value="&CDA_SIDE;">aero/cda-side-m2</property>
    <property value="&CDA_TOP;">aero/cda-top-m2</property>
    <!-- Motor lag: the exact discrete first-order step w += (w_ref - w)(1 - exp(-dt/tau)), with
         rotors_simulator's faster time constant when speeding up and the slower one when slowing down
         (its FirstOrderFilter). dt is fixed for a run, so 1 - exp(-dt/tau) is a constant: these are its
         values for dt = 1 ms; JSBSimQuad sets them from the time constants above for its own dt, per rotor (an
         airframe may have one slower motor). -->
    <property value="0.07688365361336424">rotors/fl/lag-factor-up</property>
    <property value="0.03921056084767682">rotors/fl/lag-factor-down</property>
    <property value="0.07688365361336424">rotors/fr/lag-factor-up</property>
    <property value="0.03921056084767682">rotors/fr/lag-factor-down</property>
    <property value="0.07688365361336424">rotors/rr/lag-factor-up</property>
    <property value="0.03921056084767682">rotors/rr/lag-factor-down</property>
    <property value="0.07688365361336424">rotors/rl/lag-factor-up</property>
    <property value="0.03921056084767682">rotors/rl/lag-factor-down</property>

    <property value="0">rotors/fl/cmd-norm</property>
    <property value="0">rotors/fr/cmd-norm</property>
    <property value="0">rotors/rr/cmd-norm</property>
    <property value="0">rotors/rl/cmd-norm</property>
    <property value="0">rotors/fl/speed-rad_sec</property>
    <property value="0">rotors/fr/speed-rad_sec</property>
    <property value="0">rotors/rr/speed-rad_sec</property>
    <property value="0">rotors/rl/speed-rad_sec</property>

    <!-- Per rotor: the clipped reference speed, then one lag step. Each speed reads its own value from the
         previous frame. -->
    <channel name="rotor fl: front-left, spins CW seen from above">
      <pure_gain name="rotors/fl/ref-rad_sec">
        <input>rotors/fl/cmd-norm</input>
        <gain>&MAX_SPEED;</gain>
        <clipto>
          <min>0</min>
          <max>&MAX_SPEED;</max>
        </clipto>
      </pure_gain>
      <fcs_function name="rotors/fl/speed-rad_sec">
        <function>
          <sum>
            <property>rotors/fl/speed-rad_sec</property>
            <product>
              <difference>
                <property>rotors/fl/ref-rad_sec</property>
                <property>rotors/fl/speed-rad_sec</property>
              </difference>
              <ifthen>
                <gt>
                  <property>rotors/fl/ref-rad_sec</property>
                  <property>rotors/fl/speed-rad_sec</property>
                </gt>
                <property>rotors/fl/lag-factor-up</property>
                <property>rotors/fl/lag-factor-down</property>
              </ifthen>
            </product>
          </sum>
        </function>
      </fcs_function>
    </channel>
    <channel name="rotor fr: front-right, spins CCW seen from above">
      <pure_gain name="rotors/fr/ref-rad_sec">
        <input>rotors/fr/cmd-norm</input>
        <gain>&MAX_SPEED;</gain>
        <clipto>
          <min>0</min>
          <max>&MAX_SPEED;</max>
        </clipto>
      </pure_gain>
      <fcs_function name="rotors/fr/speed-rad_sec">
        <function>
          <sum>
            <property>rotors/fr/speed-rad_sec</property>
            <product>
              <difference>
                <property>rotors/fr/ref-rad_sec</property>
                <property>rotors/fr/speed-rad_sec</property>
              </difference>
              <ifthen>
                <gt>
                  <property>rotors/fr/ref-rad_sec</property>
                  <property>rotors/fr/speed-rad_sec</property>
                </gt>
                <property>rotors/fr/lag-factor-up</property>
                <property>rotors/fr/lag-factor-down</property>
              </ifthen>
            </product>
          </sum>
        </function>
      </fcs_function>
    </channel>
    <channel name="rotor rr: rear-right, spins CW seen from above">
      <pure_gain name="rotors/rr/ref-rad_sec">
        <input>rotors/rr/cmd-norm</input>
        <gain>&MAX_SPEED;</gain>
        <clipto>
          <min>0</min>
          <max>&MAX_SPEED;</max>
        </clipto>
      </pure_gain>
      <fcs_function name="rotors/rr/speed-rad_sec">
        <function>
          <sum>
            <property>rotors/rr/speed-rad_sec</property>
            <product>
              <difference>
                <property>rotors/rr/ref-rad_sec</property>
                <property>rotors/rr/speed-rad_sec</property>
              </difference>
              <ifthen>
                <gt>
                  <property>rotors/rr/ref-rad_sec</property>
                  <property>rotors/rr/speed-rad_sec</property>
                </gt>
                <property>rotors/rr/lag-factor-up</property>
                <property>rotors/rr/lag-factor-down</property>
              </ifthen>
            </product>
          </sum>
        </function>
      </fcs_function>
    </channel>
    <channel name="rotor rl: rear-left, spins CCW seen from above">
      <pure_gain name="rotors/rl/ref-rad_sec">
        <input>rotors/rl/cmd-norm</input>
        <gain>&MAX_SPEED;</gain>
        <clipto>
          <min>0</min>
          <max>&MAX_SPEED;</max>
        </clipto>
      </pure_gain>
      <fcs_function name="rotors/rl/speed-rad_sec">
        <function>
          <sum>
            <property>rotors/rl/speed-rad_sec</property>
            <product>
              <difference>
                <property>rotors/rl/ref-rad_sec</property>
                <property>rotors/rl/speed-rad_sec</property>
              </difference>
              <ifthen>
                <gt>
                  <property>rotors/rl/ref-rad_sec</property>
                  <property>rotors/rl/speed-rad_sec</property>
                </gt>
                <property>rotors/rl/lag-factor-up</property>
                <property>rotors/rl/lag-factor-down</property>
              </ifthen>
            </product>
          </sum>
        </function>
      </fcs_function>
    </channel>
  </system>

  <external_reactions>
    <!-- Each rotor's thrust k w^2 along body -Z at its hub, so JSBSim makes the roll and pitch moments from
         the lever arms: more thrust on the left pair rolls right (+p), on the front pair pitches up. The
         thrust is computed where it is used, not in a system: one function fewer per rotor per frame. -->

    <force name="rotor-fl" frame="BODY">
      <function>
        <product>
          <value>0.2248089</value> <!-- N to lbf -->
          <product>
            <value>&K_FL;</value>
            <property>rotors/fl/speed-rad_sec</property>
            <property>rotors/fl/speed-rad_sec</property>
          </product>
        </product>
      </function>
      <location unit="M">
        <x>-0.127279</x>
        <y>-0.127279</y>
        <z>0.023</z>
      </location>
      <direction>
        <x>0</x>
        <y>0</y>
        <z>-1</z>
      </direction>
    </force>
    <force name="rotor-fr" frame="BODY">
      <function>
        <product>
          <value>0.2248089</value> <!-- N to lbf -->
          <product>
            <value>&K_FR;</value>
            <property>rotors/fr/speed-rad_sec</property>
            <property>rotors/fr/speed-rad_sec</property>
          </product>
        </product>
      </function>
      <location unit="M">
        <x>-0.127279</x>
        <y>0.127279</y>
        <z>0.023</z>
      </location>
      <direction>
        <x>0</x>
        <y>0</y>
        <z>-1</z>
      </direction>
    </force>
    <force name="rotor-rr" frame="BODY">
      <function>
        <product>
          <value>0.2248089</value> <!-- N to lbf -->
          <product>
            <value>&K_RR;</value>
            <property>rotors/rr/speed-rad_sec</property>
            <property>rotors/rr/speed-rad_sec</property>
          </product>
        </product>
      </function>
      <location unit="M">
        <x>0.127279</x>
        <y>0.127279</y>
        <z>0.023</z>
      </location>
      <direction>
        <x>0</x>
        <y>0</y>
        <z>-1</z>
      </direction>
    </force>
    <force name="rotor-rl" frame="BODY">
      <function>
        <product>
          <value>0.2248089</value> <!-- N to lbf -->
          <product>
            <value>&K_RL;</value>
            <property>rotors/rl/speed-rad_sec</property>
            <property>rotors/rl/speed-rad_sec</property>
          </product>
        </product>
      </function>
      <location unit="M">
        <x>0.127279</x>
        <y>-0.127279</y>
        <z>0.023</z>
      </location>
      <direction>
        <x>0</x>
        <y>0</y>
        <z>-1</z>
      </direction>
    </force>
    <!-- Reaction torques about body z: +c T for the CCW rotors (FR, RL), -c T for the CW ones (a property
         read with a leading minus is negated). -->
    <moment name="rotor-reaction" frame="BODY">
      <function>
        <product>
          <value>0.7375621</value> <!-- N m to lbf ft -->
          <value>&MOMENT_CONSTANT;</value>
          <sum>
            <product>
              <value>&K_FL;</value>
              <property>-rotors/fl/speed-rad_sec</property>
              <property>rotors/fl/speed-rad_sec</property>
            </product>
            <product>
              <value>&K_FR;</value>
              <property>rotors/fr/speed-rad_sec</property>
              <property>rotors/fr/speed-rad_sec</property>
            </product>
            <product>
              <value>&K_RR;</value>
              <property>-rotors/rr/speed-rad_sec</property>
              <property>rotors/rr/speed-rad_sec</property>
            </product>
            <product>
              <value>&K_RL;</value>
              <property>rotors/rl/speed-rad_sec</property>
              <property>rotors/rl/speed-rad_sec</property>
            </product>
          </sum>
        </product>
      </function>
      <direction>
        <x>0</x>
        <y>0</y>
        <z>1</z>
      </direction>
    </moment>
  </external_reactions>

  <aerodynamics>
    <!-- Body axes, forces in lbf at the CG. Two drags on the air-relative velocity (so the wind acts
         through them): the rotors' induced drag, linear in the in-plane airspeed and in the summed
         rotor speed (rotors_simulator's rotor_drag_coefficient; at hover about 0.21 N per m/s), and
         the body's quadratic drag. -->
    <!-- The rotor drag's summed rotor speed, once for both axes (a system component would cost more). -->
    <function name="rotors/speed-sum-rad_sec">
      <sum>
        <property>rotors/fl/speed-rad_sec</property>
        <property>rotors/fr/speed-rad_sec</property>
        <property>rotors/rr/speed-rad_sec</property>
        <property>rotors/rl/speed-rad_sec</property>
      </sum>
    </function>
    <!-- The airspeed in the rotor plane, evaluated here (after JSBSim's Auxiliary model has this frame's
         air-relative velocity) rather than in a system, which would see the previous frame's. -->
    <function name="aero/inplane-airspeed-fps">
      <pow>
        <sum>
          <product>
            <property>velocities/u-aero-fps</property>
            <property>velocities/u-aero-fps</property>
          </product>
          <product>
            <property>velocities/v-aero-fps</property>
            <property>velocities/v-aero-fps</property>
          </product>
        </sum>
        <value>0.5</value>
      </pow>
    </function>

    <axis name="X" frame="BODY">
      <function name="aero/force/x-rotor-drag-lbs">
        <product>
          <value>-0.06852175</value> <!-- m/s per ft/s times lbf per N -->
          <value>&ROTOR_DRAG;</value>
          <property>rotors/speed-sum-rad_sec</property>
          <property>velocities/u-aero-fps</property>
        </product>
      </function>
      <function name="aero/force/x-body-drag-lbs">
        <product>
          <value>-5.3819552</value> <!-- 0.5, and m^2 to ft^2 -->
          <property>atmosphere/rho-slugs_ft3</property>
          <value>&CDA_SIDE;</value>
          <property>aero/inplane-airspeed-fps</property>
          <property>velocities/u-aero-fps</property>
        </product>
      </function>
    </axis>
    <axis name="Y" frame="BODY">
      <function name="aero/force/y-rotor-drag-lbs">
        <product>
          <value>-0.06852175</value>
          <value>&ROTOR_DRAG;</value>
          <property>rotors/speed-sum-rad_sec</property>
          <property>velocities/v-aero-fps</property>
        </product>
      </function>
      <function name="aero/force/y-body-drag-lbs">
        <product>
          <value>-5.3819552</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>&CDA_SIDE;</value>
          <property>aero/inplane-airspeed-fps</property>
          <property>velocities/v-aero-fps</property>
        </product>
      </function>
    </axis>
    <axis name="Z" frame="BODY">
      <function name="aero/force/z-body-drag-lbs">
        <product>
          <value>-5.3819552</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>&CDA_TOP;</value>
          <property>velocities/w-aero-fps</property>
          <abs><property>velocities/w-aero-fps</property></abs>
        </product>
      </function>
    </axis>
    <!-- No aerodynamic moment is modelled; the axes are declared so JSBSim knows the moment frame
         (otherwise it says so on the console). -->
    <axis name="ROLL" frame="BODY">
      <function name="aero/moment/roll-lbsft">
        <value>0</value>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
