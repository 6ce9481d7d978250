<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for the fleet's nodes (FASTRTPS_DEFAULT_PROFILES_FILE).

  A service server may answer a request before it has matched the caller's
  response reader; rmw_fastrtps then waits for the match for the response
  writer's max_blocking_time (100 ms by default) and otherwise drops the
  answer ("failed to send response (timeout)"), so the caller waits forever.
  On a loaded 2-core machine, discovery can take longer than 100 ms; 1 s is
  ample, and the wait only ever happens for a caller that is still matching.
  rmw_fastrtps reads the profile named "service" for every service's writer
  (ros2/rmw_fastrtps#704).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>1</sec>
          </max_blocking_time>
        </reliability>
      </qos>
    </publisher>
  </profiles>
</dds>
