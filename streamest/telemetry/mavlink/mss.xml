<?xml version="1.0"?>
<!-- streamest MSS dialect: the Sloshsat-like motion-sensing subsystem's downlink over MAVLink 2.
     Message IDs 44000-44009 lie in a private range clear of the allocated ones; the module is
     generated from this file by pymavlink's mavgen (wire protocol 2.0) at first use, never by hand.
     Sample times are int64 nanoseconds and raw counts are integers, so that nothing is lost
     against the MCAP recording; float fields are float32, as the recording's are. -->
<mavlink>
  <include>minimal.xml</include>
  <dialect>44</dialect>
  <messages>
    <message id="44000" name="MSS_FRAME">
      <description>One 30 Hz MSS sample: raw accelerometer counts and gyro rates.</description>
      <field type="int64_t" name="t_ns">Sample time, ns since the mission epoch (the recording's log time).</field>
      <field type="uint32_t" name="counter">Frame counter: samples since the mission epoch (t = counter / rate); the ground detects loss from its gaps.</field>
      <field type="int32_t[8]" name="accel_counts">Raw accelerometer ADC counts, in the body's accelerometer order; entries past accel_count are zero.</field>
      <field type="float[3]" name="gyro_rad_s">Gyro outputs along the body's gyro axes, rad/s.</field>
      <field type="uint8_t" name="accel_count">Number of accelerometers in accel_counts.</field>
    </message>
    <message id="44001" name="MSS_HOUSEKEEPING">
      <description>One 3 Hz housekeeping sample: temperatures, high pressure, bus voltage.</description>
      <field type="int64_t" name="t_ns">Sample time, ns since the mission epoch.</field>
      <field type="float[8]" name="accel_temperature_degC">Accelerometer temperatures, degC, in the body's accelerometer order.</field>
      <field type="float" name="box_temperature_degC">MSS electronics-box temperature T_b, degC.</field>
      <field type="float" name="hpt_bar">High-pressure transducer, bar.</field>
      <field type="float" name="bus_voltage_V">Bus voltage, V.</field>
      <field type="uint8_t" name="accel_count">Number of accelerometers in accel_temperature_degC.</field>
      <extensions/>
      <field type="float" name="gyro_temperature_degC">Gyro block temperature, degC.</field>
    </message>
    <message id="44002" name="MSS_EVENT">
      <description>A discrete event: thruster firing, tank opening, MSS switch-on.</description>
      <field type="int64_t" name="t_ns">Event time, ns since the mission epoch.</field>
      <field type="double" name="duration_s">Firing duration, s (thruster).</field>
      <field type="double" name="value">HPT after a tank opening, bar.</field>
      <field type="char[16]" name="kind">thruster | tank_open | mss_on | free_flight.</field>
      <field type="char[16]" name="name">Thruster pair (e.g. Z2-Z3) or tank name.</field>
      <field type="char[64]" name="text">Free text.</field>
    </message>
    <message id="44003" name="MSS_SOURCE">
      <description>Once a second: what is being downlinked, so that the ground can check it models the same body.</description>
      <field type="uint32_t" name="frames_sent">Frames sent so far on this link.</field>
      <field type="char[16]" name="body_sha">First 16 hex digits of the sha256 of the body description (canonical JSON).</field>
      <field type="char[48]" name="accel_names">Accelerometer names, comma-separated, in counts order.</field>
    </message>
  </messages>
</mavlink>
