<?xml version="1.0" encoding="UTF-8"?>
<TimeSeries xmlns="http://www.wldelft.nl/fews/PI" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://www.wldelft.nl/fews/PI http://fews.wldelft.nl/schemas/version1.0/pi-schemas/pi_timeseries.xsd" version="1.2">
    <timeZone>2.0</timeZone>

    <series>
        <header>
            <type>instantaneous</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>FEWS_T1</locationId>
            <parameterId>H.obs</parameterId>
            <timeStep unit="nonequidistant"/>
            <startDate date="2005-10-19" time="02:00:00"/>
            <endDate date="2005-10-19" time="02:17:00"/>
            <missVal>-999.0</missVal>
            <stationName>FEWS_T1</stationName>
            <units>cm</units>
        </header>
        <event date="2005-10-19" time="02:00:00" value="120.0" flag="0"/>
        <event date="2005-10-19" time="02:05:00" value="125.5" flag="0"/>
        <event date="2005-10-19" time="02:10:00" value="-999.0" flag="9"/>
        <event date="2005-10-19" time="02:17:00" value="131.25" flag="0"/>
    </series>
    <series>
        <header>
            <type>instantaneous</type>
            <moduleInstanceId>ImportSewerForecast</moduleInstanceId>
            <locationId>V1</locationId>
            <parameterId>Q.obs</parameterId>
            <timeStep unit="second" multiplier="300"/>
            <startDate date="2005-10-19" time="02:00:00"/>
            <endDate date="2005-10-19" time="02:10:00"/>
            <missVal>-999.0</missVal>
            <stationName>V1</stationName>
            <units>l/s</units>
        </header>
        <event date="2005-10-19" time="02:00:00" value="35.0" flag="0"/>
        <event date="2005-10-19" time="02:05:00" value="40.0" flag="0"/>
        <event date="2005-10-19" time="02:10:00" value="42.5" flag="0"/>
    </series>
</TimeSeries>
