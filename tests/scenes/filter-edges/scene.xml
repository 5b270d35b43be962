<scene version="3.0.0">
	<!-- High-contrast edges for the pixel-filter comparison with Mitsuba
	     (tests/test_mitsuba_filters.py): two lights seen directly, their
	     edges on the 8 x 8 blocks' boundaries or half a pixel from the film's
	     edges (one crossing its left border), a dim sky, a diffuse ball lit by both. -->
	<default name="rfilter" value="gaussian"/>
	<sensor type="perspective" id="cam">
		<float name="fov" value="40"/>
		<transform name="to_world">
			<lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/>
		</transform>
		<film type="hdrfilm">
			<integer name="width" value="48"/>
			<integer name="height" value="32"/>
			<rfilter type="$rfilter"/>
		</film>
	</sensor>

	<!-- At z = 0 a pixel is 2 * 4 tan(20 deg) / 48 = 0.0606617 units: film x in
	     [-10, 8] and y in [8, 24] (left), x in [24, 47.5] and y in [0.5, 16]
	     (right: half a pixel from the film's top and right edges). -->
	<shape type="rectangle" id="left-light">
		<transform name="to_world">
			<scale x="0.545955" y="0.485294"/>
			<translate x="-1.516543" y="0"/>
		</transform>
		<emitter type="area"><rgb name="radiance" value="8"/></emitter>
	</shape>
	<shape type="rectangle" id="right-light">
		<transform name="to_world">
			<scale x="0.712775" y="0.470128"/>
			<translate x="0.712775" y="0.470128"/>
		</transform>
		<emitter type="area"><rgb name="radiance" value="4, 6, 8"/></emitter>
	</shape>
	<shape type="sphere" id="ball">
		<point name="center" x="0.35" y="-0.55" z="1.2"/>
		<float name="radius" value="0.3"/>
		<bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.6, 0.5"/></bsdf>
	</shape>
	<emitter type="constant"><rgb name="radiance" value="0.05"/></emitter>
</scene>
