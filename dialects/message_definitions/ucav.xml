<?xml version="1.0"?>
<!-- ucavlink dialect: the state, prediction, link status and pilot command of the delay-compensating
     gateway. Message ids 43000-43003: 42000-42001 belong to icarous.xml, which ardupilotmega.xml (MAVProxy, QGC) includes. MAVLink 2 only. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>42</dialect>
  <enums>
    <enum name="UCAV_PREDICTOR">
      <description>The predictor that produced a UCAV_PREDICTION.</description>
      <entry value="0" name="UCAV_PREDICTOR_NONE"><description>Newest delayed sample shown as is.</description></entry>
      <entry value="1" name="UCAV_PREDICTOR_CV"><description>Constant-velocity extrapolation.</description></entry>
      <entry value="2" name="UCAV_PREDICTOR_CA"><description>Constant-acceleration extrapolation.</description></entry>
      <entry value="3" name="UCAV_PREDICTOR_SMITH"><description>Fixed first-order Smith predictor.</description></entry>
      <entry value="4" name="UCAV_PREDICTOR_ADAPTIVE_SMITH"><description>First-order model identified online by RLS.</description></entry>
      <entry value="5" name="UCAV_PREDICTOR_RBF"><description>Causal adaptive RBF observer-predictor.</description></entry>
      <entry value="6" name="UCAV_PREDICTOR_PAPER"><description>The paper's non-causal predictor (simulation only).</description></entry>
      <entry value="7" name="UCAV_PREDICTOR_LEARNED"><description>Learned linear model of aircraft plus CAS identified online (RLS), hindcast-checked with fallback to the baselines; the default causal predictor.</description></entry>
    </enum>
    <enum name="UCAV_PREDICTION_FLAGS" bitmask="true">
      <description>State of a prediction.</description>
      <entry value="1" name="UCAV_PREDICTION_FLAGS_STALE"><description>No fresh telemetry within the horizon: the prediction is held, not extrapolated.</description></entry>
      <entry value="2" name="UCAV_PREDICTION_FLAGS_FALLBACK"><description>The learned model is not trusted yet; a baseline is shown.</description></entry>
    </enum>
    <enum name="UCAV_DELAY_SOURCE">
      <description>How the gateway knows the age of the vehicle's samples (docs/design.md, "Vehicle time").</description>
      <entry value="0" name="UCAV_DELAY_SOURCE_UNKNOWN"><description>No estimate yet (or a sender without these fields).</description></entry>
      <entry value="1" name="UCAV_DELAY_SOURCE_INJECTED"><description>The gateway injects the delay itself: each sample's age is known exactly.</description></entry>
      <entry value="2" name="UCAV_DELAY_SOURCE_SYSTEM_TIME"><description>The vehicle's Unix time (SYSTEM_TIME) against the gateway's synchronised Unix clock.</description></entry>
      <entry value="3" name="UCAV_DELAY_SOURCE_TIMESYNC"><description>Clock offset from TIMESYNC exchanges; the unknown asymmetry of the round trip bounded by RTT/2.</description></entry>
      <entry value="4" name="UCAV_DELAY_SOURCE_MIN_FILTER"><description>Minimum of arrival minus vehicle time: delays read low by the link's minimum delay.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="UCAV_STATE">
      <description>True state of the simulated UCAV (simulation only), sent by the vehicle.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time since boot.</field>
      <field type="float" name="altitude_m" units="m">True altitude H (MSL).</field>
      <field type="float" name="climb_m_s" units="m/s">True climb rate V_y, positive up.</field>
      <field type="float" name="accel_m_s2" units="m/s/s">True vertical (normal) acceleration a_y.</field>
      <field type="float" name="alpha_rad" units="rad">Angle of attack.</field>
      <field type="float" name="pitch_rate_rad_s" units="rad/s">Pitch rate q.</field>
      <field type="float" name="pitch_rad" units="rad">Pitch angle theta.</field>
      <field type="float" name="elevator_rad" units="rad">Elevator deflection after actuator backlash and dead zone.</field>
      <field type="float" name="applied_accel_cmd_m_s2" units="m/s/s">Acceleration command a_yc the CAS is tracking (0 after the command timeout).</field>
    </message>
    <message id="43001" name="UCAV_PREDICTION">
      <description>Delayed and delay-compensated state, emitted by the gateway (component 240).</description>
      <field type="uint64_t" name="time_usec" units="us">Gateway time since start.</field>
      <field type="float" name="delayed_altitude_m" units="m">Newest received (delayed) altitude.</field>
      <field type="float" name="delayed_climb_m_s" units="m/s">Newest received (delayed) climb rate.</field>
      <field type="float" name="delayed_accel_m_s2" units="m/s/s">Newest received (delayed) vertical acceleration.</field>
      <field type="float" name="predicted_altitude_m" units="m">Predicted present altitude.</field>
      <field type="float" name="predicted_climb_m_s" units="m/s">Predicted present climb rate.</field>
      <field type="float" name="predicted_accel_m_s2" units="m/s/s">Predicted present vertical acceleration.</field>
      <field type="float" name="sample_age_s" units="s">Age of the newest sample when this prediction was made.</field>
      <field type="uint8_t" name="target_system">System id of the vehicle this prediction is for.</field>
      <field type="uint8_t" name="predictor" enum="UCAV_PREDICTOR">Predictor that produced it.</field>
      <field type="uint8_t" name="flags" enum="UCAV_PREDICTION_FLAGS" display="bitmask">Prediction state.</field>
    </message>
    <message id="43002" name="UCAV_LINK_STATUS">
      <description>State of the emulated link, emitted by the gateway (component 240).</description>
      <field type="uint64_t" name="time_usec" units="us">Gateway time since start.</field>
      <field type="float" name="uplink_delay_s" units="s">Current uplink (GCS to vehicle) delay.</field>
      <field type="float" name="downlink_delay_s" units="s">Current downlink (vehicle to GCS) delay.</field>
      <field type="float" name="uplink_loss" units="%">Fraction of uplink frames dropped so far, percent.</field>
      <field type="float" name="downlink_loss" units="%">Fraction of downlink frames dropped so far, percent.</field>
      <field type="uint32_t" name="uplink_frames">Uplink frames received from ground stations.</field>
      <field type="uint32_t" name="downlink_frames">Downlink frames received from the vehicle.</field>
      <field type="uint32_t" name="dropped_frames">Frames dropped by loss, queue limits or rate limits, both directions.</field>
      <field type="uint32_t" name="crc_errors">Frames with a bad CRC, both directions.</field>
      <field type="uint32_t" name="signing_rejections">Uplink frames rejected by MAVLink 2 signing.</field>
      <field type="uint16_t" name="uplink_queue">Frames waiting in the uplink delay queue.</field>
      <field type="uint16_t" name="downlink_queue">Frames waiting in the downlink delay queue.</field>
      <field type="uint8_t" name="stale">1 when the vehicle has been silent longer than the prediction horizon.</field>
      <extensions/>
      <field type="uint8_t" name="delay_source" enum="UCAV_DELAY_SOURCE">How the sample ages the compensation uses are known.</field>
      <field type="float" name="est_downlink_delay_s" units="s">Age of the newest vehicle sample on arrival at the gateway, by that source (NaN: unknown).</field>
      <field type="float" name="est_uplink_delay_s" units="s">Ground-to-vehicle delay of the newest TIMESYNC request (NaN: unknown).</field>
      <field type="float" name="delay_error_s" units="s">Bound on the error of the two estimates (MIN_FILTER: they may also read low by the link's unseen minimum delay).</field>
    </message>
    <message id="43003" name="UCAV_ACCEL_COMMAND">
      <description>Pilot's vertical acceleration command a_yc, sent by a ground station.</description>
      <field type="uint64_t" name="time_usec" units="us">Sender time.</field>
      <field type="float" name="accel_cmd_m_s2" units="m/s/s">Commanded vertical acceleration a_yc, positive up.</field>
      <field type="uint8_t" name="target_system">System id.</field>
      <field type="uint8_t" name="target_component">Component id.</field>
    </message>
  </messages>
</mavlink>
